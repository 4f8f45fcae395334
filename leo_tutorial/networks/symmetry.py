"""Group actions used by the Q-networks and their tests.

Two symmetry groups act on a top-down heightmap ``I`` of shape (B, 1, H, W):

* **D4** (used by ``Q_xy``): the 4 quarter turns of the square, each optionally preceded
  by a mirror flip. We number its 8 elements ``g = 0..7`` exactly as escnn's
  ``flipRot2dOnR2(4)`` lists them: ``g = 4 * flip + quarter_turns``. Element ``g`` acts
  on an image by first mirroring the columns (when ``flip == 1``) and then turning it
  ``quarter_turns`` times with ``torch.rot90(..., dims=(-2, -1))``. The test suite checks
  that this matches escnn's own ``GeometricTensor.transform``.
* **C_{2R}** (used by ``Q_theta``): rotations of the P x P patch by multiples of
  ``pi / R`` radians. A gripper rotation index ``i`` in ``0..R-1`` means the angle
  ``i * pi / R`` radians; angles ``theta`` and ``theta + pi`` are the same grasp for a
  symmetric parallel-jaw gripper, so indices live modulo ``R``.

Pixels are ``(row, col)`` integer pairs, row 0 at the top of the image.
"""
from __future__ import annotations

import torch

D4_ORDER = 8  #: number of elements of the dihedral group D4


def _check_d4_element(g) -> tuple[int, int]:
    if isinstance(g, bool) or not isinstance(g, int) or not 0 <= g < D4_ORDER:
        raise ValueError(
            f"D4 element g={g!r} is not valid: use an int in 0..7 "
            "(g = 4 * flip + quarter_turns)"
        )
    return g // 4, g % 4


def d4_transform_image(images: torch.Tensor, g: int) -> torch.Tensor:
    """Apply D4 element ``g`` to images of shape (..., H, W); returns the same shape
    (H and W swap for odd quarter turns).

    The flip mirrors the columns (left-right), then ``g % 4`` counter-clockwise quarter
    turns follow, so ``d4_transform_image(x, 1)`` equals ``torch.rot90(x, 1, (-2, -1))``.
    """
    flip, turns = _check_d4_element(g)
    if not isinstance(images, torch.Tensor) or images.dim() < 2:
        raise TypeError(f"images must be a tensor (..., H, W); got {type(images).__name__}")
    if flip:
        images = torch.flip(images, dims=(-1,))
    return torch.rot90(images, turns, dims=(-2, -1))


def d4_transform_pixel(pixels: torch.Tensor, g: int, height: int, width: int) -> torch.Tensor:
    """Where pixel ``(row, col)`` of an H x W image lands in ``d4_transform_image(I, g)``.

    ``pixels``: integer tensor (..., 2) of (row, col). Returns a tensor of the same shape,
    so that ``d4_transform_image(I, g)[..., r', c'] == I[..., r, c]``.
    """
    flip, turns = _check_d4_element(g)
    if pixels.shape[-1] != 2:
        raise ValueError(f"pixels must have shape (..., 2) as (row, col); got {tuple(pixels.shape)}")
    row, col = pixels[..., 0], pixels[..., 1]
    if flip:
        col = (width - 1) - col
    for _ in range(turns):
        # one counter-clockwise quarter turn: (r, c) -> (W - 1 - c, r), and H, W swap
        row, col = (width - 1) - col, row
        height, width = width, height
    return torch.stack([row, col], dim=-1)


def rotate_rotation_index(index: int | torch.Tensor, k: int, n_rotations: int) -> int | torch.Tensor:
    """The group action on gripper rotation indices: rotating the scene by ``k * pi / R``
    radians turns the best grasp at index ``i`` (angle ``i * pi / R``) into ``(i + k) mod R``.

    Works on ints and on integer tensors. ``n_rotations`` is R (16 in the paper).
    """
    if isinstance(n_rotations, bool) or not isinstance(n_rotations, int) or n_rotations < 1:
        raise ValueError(f"n_rotations={n_rotations!r} must be a positive int (R, e.g. 16)")
    if isinstance(k, bool) or not isinstance(k, int):
        raise TypeError(f"k={k!r} must be an int: the number of pi/R steps to rotate by")
    return (index + k) % n_rotations


def rotate_patch_quarter_turns(patches: torch.Tensor, quarter_turns: int) -> torch.Tensor:
    """Rotate (B, C, P, P) patches by ``quarter_turns * pi / 2`` radians counter-clockwise,
    which is the exact-on-the-grid C_{2R} element ``k = quarter_turns * R / 2``."""
    return torch.rot90(patches, quarter_turns, dims=(-2, -1))


def crop_patch(heightmap: torch.Tensor, pixels: torch.Tensor, size: int) -> torch.Tensor:
    """Cut a ``size x size`` patch centred on each pixel; zero padding beyond the borders.

    heightmap: (B, 1, H, W) float, metres. pixels: (B, 2) long (row, col). Returns
    (B, 1, size, size). For even ``size`` the pixel sits at index ``(size//2, size//2)`` of
    the patch (just below-right of the geometric centre), for odd ``size`` exactly in the
    middle. Used by ``Q_theta``, which rotates the gripper about this pixel.
    """
    if heightmap.dim() != 4:
        raise ValueError(f"heightmap must be (B, C, H, W); got shape {tuple(heightmap.shape)}")
    if pixels.dim() != 2 or pixels.shape != (heightmap.shape[0], 2):
        raise ValueError(
            f"pixels must be (B, 2) = ({heightmap.shape[0]}, 2) long (row, col); "
            f"got {tuple(pixels.shape)}"
        )
    if pixels.dtype not in (torch.int64, torch.int32):
        raise TypeError(f"pixels must be an integer tensor (row, col); got dtype {pixels.dtype}")
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ValueError(f"size={size!r} must be a positive int (patch side in pixels)")
    batch, _, height, width = heightmap.shape
    if batch and (pixels.min() < 0 or pixels[:, 0].max() >= height or pixels[:, 1].max() >= width):
        raise ValueError(
            f"pixels must lie inside the {height} x {width} heightmap; got rows "
            f"{pixels[:, 0].tolist()} cols {pixels[:, 1].tolist()}"
        )
    half = size // 2
    padded = torch.nn.functional.pad(heightmap, (half, size - half, half, size - half))
    offsets = torch.arange(size, device=heightmap.device)
    # In padded coordinates the patch of pixel (r, c) starts at (r, c).
    rows = pixels[:, 0:1].long() + offsets  # (B, size)
    cols = pixels[:, 1:2].long() + offsets
    batch_index = torch.arange(batch, device=heightmap.device)[:, None, None]
    patch = padded.permute(0, 2, 3, 1)[batch_index, rows[:, :, None], cols[:, None, :]]
    return patch.permute(0, 3, 1, 2).contiguous()
