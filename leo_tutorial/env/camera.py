"""The top-down heightmap camera and the pixel <-> world conversions.

The workspace is a square of side ``workspace_size`` metres centred at ``center`` on the
table. The heightmap has ``size x size`` pixels; pixel (row, col) covers the square whose
centre is::

    x = center_x - workspace_size / 2 + (row + 0.5) * pixel_size     (row follows world x)
    y = center_y - workspace_size / 2 + (col + 0.5) * pixel_size     (col follows world y)

Heights are metres above the table. pybullet has no orthographic camera, so we look down from
10 m with a field of view just wide enough for the workspace (about 1.7 degrees): the depth
buffer then gives heights to a fraction of a millimetre (checked in tests against cube heights).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import AbstractContextManager

import numpy as np
import pybullet as pb

CAMERA_HEIGHT = 10.0  # m above the table


def conversion_problem(out: object, kind: str) -> str | None:
    """Why a student's conversion result ``out`` is not the pair the course's value rule asks for (two Python
    ``kind`` -- "float" for pixel_to_world's (x, y), "int" for world_to_pixel's (row, col) -- in a tuple or a
    list, or a 1-d NumPy array of two of that dtype's kind); None when it is. The rule is the course's
    (``leo_tutorial.checks._core``, which this layer may not import), here for the one pair the environment
    takes from a student; tests/test_accepted_answers_run.py keeps it the check's, to the word."""
    what, kinds = ("the pixel (row, col)", "iu") if kind == "int" else ("the pixel centre (x, y)", "f")
    group = f"{what} should be 2 {kind}s (a tuple, a list or a 1-d NumPy array)"
    if isinstance(out, (tuple, list, np.ndarray)) and len(out) == 2 and kind == "int" \
            and all(isinstance(v, (float, np.floating)) for v in out):
        return ("floats, but pixel indices are integers (np.floor gives a float such as 64.0): return "
                "int(np.floor(...)) for each")
    if isinstance(out, np.ndarray):
        if out.shape != (2,) or out.dtype.kind not in kinds:
            return f"{group}: you returned an array of shape {out.shape} and dtype {out.dtype}"
        return None
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return f"{group}, got {type(out).__name__}"
    for i, v in enumerate(out):
        python = isinstance(v, float) if kind == "float" else isinstance(v, int) and not isinstance(v, bool)
        if not python:
            got = (f"the {type(v).__name__} {v!r}" if type(v).__module__ == "builtins"
                   else f"a {type(v).__module__.split('.')[0]}.{type(v).__name__}")
            return (f"entry {i} of {what} should be {'an int' if kind == 'int' else 'a float'}, a Python {kind}: you "
                    f"returned {got}; convert it with {kind}(...)")
    return None


class HeightmapCamera:
    """Renders heightmaps of one pybullet client.

    Args:
        client: pybullet physics client id.
        size: heightmap side in pixels (paper: 128).
        workspace_size: side of the workspace square in metres (paper: 0.3).
        center: (x, y) of the workspace centre in metres.
    """

    def __init__(self, client: int, size: int, workspace_size: float, center=(0.5, 0.0)):
        self.client = client
        self.size = int(size)
        self.workspace_size = float(workspace_size)
        self.center = (float(center[0]), float(center[1]))
        self.pixel_size = self.workspace_size / self.size
        cz = CAMERA_HEIGHT
        self._near, self._far = cz - 0.5, cz + 0.1
        fov = 2.0 * math.degrees(math.atan(self.workspace_size / 2.0 / cz))
        # pybullet's rasteriser samples each pixel half a pixel off its centre (measured: pixel
        # (r, c) would show pixel_to_world(r + 0.5, c - 0.5)); moving the camera by the opposite
        # half pixel makes pixel (r, c) show the world at its own centre.
        eye = (self.center[0] - 0.5 * self.pixel_size, self.center[1] + 0.5 * self.pixel_size)
        self._view = pb.computeViewMatrix([*eye, cz], [*eye, 0.0], [-1.0, 0.0, 0.0])
        self._proj = pb.computeProjectionMatrixFOV(fov, 1.0, self._near, self._far)

    # ------------------------------------------------------------------ conversions
    def conversions(self, pixel_to_world: Callable[..., tuple[float, float]] | None = None,
                    world_to_pixel: Callable[..., tuple[int, int]] | None = None
                    ) -> AbstractContextManager[HeightmapCamera]:
        """Within ``with camera.conversions(p2w, w2p):`` the camera converts with these functions
        (notebook 01's: ``p2w(row, col, size, workspace_size, center) -> (x, y)`` in metres,
        ``w2p(x, y, size, workspace_size, center) -> (row, col)`` pixels), so that every action
        the environment executes goes through them; the camera's own are back afterwards. The
        results are checked as they are used: a conversion returning something else than two
        numbers raises a TypeError that names it. What they may return is the course's value rule, as
        notebook 01's checks apply it (:func:`conversion_problem`): an answer the check accepts drives the
        gripper, and one it refuses is refused here with the check's words."""
        import contextlib

        camera = self
        own = {"pixel_to_world": type(self).pixel_to_world, "world_to_pixel": type(self).world_to_pixel}
        given = {"pixel_to_world": pixel_to_world, "world_to_pixel": world_to_pixel}
        for name, fn in given.items():
            if fn is not None and not callable(fn):
                raise TypeError(f"{name}={fn!r}: pass a function, or None for the camera's own")

        def adapter(name, fn):
            def one(a, b):
                a, b = (v.item() if isinstance(v, np.generic) else v for v in (a, b))  # as the check calls it
                out = fn(a, b, size=camera.size, workspace_size=camera.workspace_size, center=camera.center)
                why = conversion_problem(out, "int" if name == "world_to_pixel" else "float")
                if why:
                    raise TypeError(f"your {name} returned {out!r} for ({a!r}, {b!r}): {why}")
                if name == "world_to_pixel":  # clipped to the map, as the camera's own
                    return (min(max(int(out[0]), 0), camera.size - 1), min(max(int(out[1]), 0), camera.size - 1))
                return float(out[0]), float(out[1])

            def convert(a, b):
                if np.ndim(a) or np.ndim(b):  # the env asks for whole grids of pixels at once
                    a, b = np.broadcast_arrays(np.asarray(a), np.asarray(b))
                    pairs = [one(x.item(), y.item()) for x, y in zip(a.ravel(), b.ravel())]
                    return tuple(np.array([p[k] for p in pairs]).reshape(a.shape) for k in (0, 1))
                return one(a, b)
            return convert

        @contextlib.contextmanager
        def using():
            for name, fn in given.items():
                if fn is not None:
                    setattr(camera, name, adapter(name, fn))
            try:
                yield camera
            finally:
                for name in own:
                    camera.__dict__.pop(name, None)

        return using()

    def pixel_to_world(self, row: float | np.ndarray, col: float | np.ndarray) -> tuple[float, float]:
        """World (x, y) in metres of the centre of pixel (row, col)."""
        half = self.workspace_size / 2.0
        return (self.center[0] - half + (row + 0.5) * self.pixel_size,
                self.center[1] - half + (col + 0.5) * self.pixel_size)

    def world_to_pixel(self, x: float, y: float) -> tuple[int, int]:
        """The pixel (row, col) whose square contains world point (x, y), clipped to the map."""
        half = self.workspace_size / 2.0
        row = int(math.floor((x - self.center[0] + half) / self.pixel_size))
        col = int(math.floor((y - self.center[1] + half) / self.pixel_size))
        return min(max(row, 0), self.size - 1), min(max(col, 0), self.size - 1)

    def in_workspace(self, x: float, y: float, margin: float = 0.0) -> bool:
        half = self.workspace_size / 2.0 - margin
        return abs(x - self.center[0]) <= half and abs(y - self.center[1]) <= half

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray:
        """Heightmap (size, size) float32, metres above the table (>= 0)."""
        _, _, _, depth, _ = pb.getCameraImage(
            self.size, self.size, self._view, self._proj, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        depth = np.asarray(depth, dtype=np.float64).reshape(self.size, self.size)
        near, far = self._near, self._far
        dist = far * near / (far - (far - near) * depth)
        height = CAMERA_HEIGHT - dist
        height[height < 1e-4] = 0.0  # below the depth buffer's resolution (0.1 mm): bare table
        return height.astype(np.float32)


def rotated_crop(image: np.ndarray, row: int, col: int, size: int, angle: float) -> np.ndarray:
    """A ``size x size`` crop of ``image`` (H, W) centred on pixel (row, col), rotated by minus
    ``angle`` (radians) so that the gripper's frame becomes the crop's frame; nearest-neighbour
    sampling, zeros outside the image. This is how the in-hand image H is made from the
    heightmap at a pick.
    """
    half = (size - 1) / 2.0
    u, v = np.meshgrid(np.arange(size) - half, np.arange(size) - half, indexing="ij")
    c, s = math.cos(angle), math.sin(angle)
    src_r = np.rint(row + c * u - s * v).astype(int)
    src_c = np.rint(col + s * u + c * v).astype(int)
    h, w = image.shape
    ok = (src_r >= 0) & (src_r < h) & (src_c >= 0) & (src_c < w)
    out = np.zeros((size, size), dtype=np.float32)
    out[ok] = image[src_r[ok], src_c[ok]]
    return out
