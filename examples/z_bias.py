"""Where does NMI put Z on each frame, and does any point selection bring it to the truth?

For each frame alone, the multi-frame NMI of :class:`kcalib.refine.RigObjective` is swept along the camera's Z
(forward) axis around the frame's calibration (-30..30 cm, 1 cm steps) with only some of its points: all, no ground
(LiDAR z > -1.4 m), ground only, near (< 15 m) or far, and the left or right half of the image. A selection that
removed the cause of the bias would bring every frame's peak near 0; a peak at +-30 cm is the sweep's end (no peak).

    python examples/z_bias.py --data ../shared/data/kitti_object/training --ids 000001 000002 000003 000004 000005
"""

from __future__ import annotations

import argparse

import torch

from kcalib.data import Frame, open_frames
from kcalib.refine import RigObjective
from kcalib.refine.landscape import perturb

SELECTIONS = {
    "all": lambda lidar, cam: torch.ones(len(lidar), dtype=torch.bool),
    "no ground": lambda lidar, cam: lidar[:, 2] > -1.4,
    "ground only": lambda lidar, cam: lidar[:, 2] <= -1.4,
    "near < 15 m": lambda lidar, cam: cam[:, 2] < 15.0,
    "far >= 15 m": lambda lidar, cam: cam[:, 2] >= 15.0,
    "left half": lambda lidar, cam: cam[:, 0] < 0.0,
    "right half": lambda lidar, cam: cam[:, 0] >= 0.0,
}


def z_peak(frame: Frame, blur_px: float, offsets: torch.Tensor) -> float:
    xi = torch.zeros(len(offsets), 6)
    xi[:, 2] = offsets
    scores = RigObjective([frame], frame.T_cam_lidar).scores(perturb(frame.T_cam_lidar, xi), blur_px)[:, 0]
    return float(offsets[int(scores.argmax())])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--ids", nargs="+", required=True)
    parser.add_argument("--blur", type=float, default=1.0)
    args = parser.parse_args()
    source = open_frames(args.data, ids=args.ids)
    frames = [source[i] for i in range(len(source))]
    offsets = torch.linspace(-0.30, 0.30, 61)
    print(f"Z peak (cm) of each frame's NMI, blur {args.blur:g} px; 0 is the calibration")
    print(f"{'points':>12} " + " ".join(f"{f.name.split('/')[-1]:>8}" for f in frames) + "  mean |peak|")
    for name, select in SELECTIONS.items():
        peaks = []
        for f in frames:
            cam = f.points[:, :3] @ f.T_cam_lidar[:3, :3].T + f.T_cam_lidar[:3, 3]
            keep = select(f.points, cam)
            peaks.append(100 * z_peak(Frame(f.image, f.points[keep], f.K, f.T_cam_lidar, f.name), args.blur, offsets))
        print(f"{name:>12} " + " ".join(f"{p:8.0f}" for p in peaks) + f"  {sum(map(abs, peaks)) / len(peaks):11.1f}")


if __name__ == "__main__":
    main()
