"""What fsurf is measured against: the paper's own algorithm in NumPy, and marching cubes plus a ray caster."""
