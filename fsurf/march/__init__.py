"""rays + kernels → first hits.

- rays: clipping, F along a ray, bracket refinement, batching; `Hits`, what every marcher returns;
- robust: the robust, monotone and newton marchers;
- frustum: the certified method (the default): interval bounds shared across the rays of frustum cells;
- proven: one ray's own proof of its first root, steered by a candidate root;
- skip: interval bounds over blocks of rays: the empty space no marcher need walk;
- roots: polynomial F solved along each ray, exactly;
- marcher: the one place that chooses which of these a scene's rays get.
"""
