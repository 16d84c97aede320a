"""What the packet-march tests set up alike: a scene's point kernel, its packet kernel and its camera's rays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsurf import camera as cameras
from fsurf.fourier.spec import resolve_boxes
from fsurf.kernels import packet as packet_kernels
from fsurf.kernels.surface import compile_surface
from fsurf.scene import scene_from_text


@dataclass
class PacketSetup:
    scene: object
    expr: object
    kernel: object  # the point kernel (fsurf.kernels.surface.Kernel)
    packet: object  # the packet kernel (fsurf.kernels.packet.Packet): exact (math.*) or vectorised (vecmath)
    p: np.ndarray
    origins: np.ndarray
    directions: np.ndarray


def packet_setup(text: str, vector: bool, size: int) -> PacketSetup:
    """`text` at size² with `set polynomial=0` (marched, not solved), its kernels and its pixel centres' rays."""
    scene = scene_from_text(f"{text}\nsize {size}x{size}\nset polynomial=0")
    eq = scene.equation
    expr = resolve_boxes(eq.expr, scene.bounds)
    kernel = compile_surface(expr, eq.parameters, eq.text)
    packet = packet_kernels.load_packet(expr, eq.parameters, eq.text, vector=vector)
    o, d = cameras.rays(scene.camera, size, size, (0.5, 0.5), None)
    return PacketSetup(scene, expr, kernel, packet, kernel.parameter_array(scene.env.parameters), o, d)


def assert_same_hits_within_tol(one, many, tol: float) -> None:
    """Two marches' hits agree (at most 2 rays grazing a silhouette go either way), their depths within 2·tol."""
    differ = np.isfinite(one.t) != np.isfinite(many.t)
    assert differ.sum() <= 2, f"{int(differ.sum())} rays hit with one and miss with the other"
    both = np.isfinite(one.t) & np.isfinite(many.t)
    assert np.abs(one.t[both] - many.t[both]).max() <= 2 * tol
