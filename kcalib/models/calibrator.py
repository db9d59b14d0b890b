"""The one interface evaluation, refinement and the command line take: anything that calibrates."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from kcalib.geometry import Camera


@runtime_checkable
class Calibrator(Protocol):
    """Anything with ``calibrate(image, pts, K, T_init, lengths=None) -> T_cam_lidar``.

    :class:`kcalib.CalibDNN`, :class:`kcalib.Cascade` and :class:`kcalib.refine.PerFrameRefinement` are calibrators;
    :func:`kcalib.eval.evaluate`, :func:`kcalib.refine.calibrate_rig` and the CLI take any of them.

    Shapes: image ``(B, 3, H, W)`` or ``(3, H, W)`` in ``[0, 1]``, points ``(B, N, 3|4)`` or ``(N, 3|4)`` in the
    LiDAR frame, ``K`` ``(B, 3, 3)`` or a :class:`~kcalib.geometry.Camera` (with distortion), ``T_init``
    ``(B, 4, 4)`` (LiDAR -> camera), ``lengths`` ``(B,)`` valid points per padded cloud; returns ``T_cam_lidar``
    ``(B, 4, 4)`` (unbatched in, unbatched out).

    Example:
        >>> from kcalib import CalibDNN
        >>> isinstance(CalibDNN(), Calibrator), isinstance(object(), Calibrator)
        (True, False)
    """

    def calibrate(
        self,
        image: torch.Tensor,
        pts: torch.Tensor,
        K: torch.Tensor | Camera,
        T_init: torch.Tensor,
        lengths: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Return the calibrated ``T_cam_lidar`` (LiDAR -> camera)."""
        ...
