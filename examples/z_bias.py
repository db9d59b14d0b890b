"""Where does NMI put Z on each frame, and does any point selection bring it to the truth?

For each frame alone, the multi-frame NMI of :class:`kcalib.refine.RigObjective` is swept along the camera's Z
(forward) axis around the frame's calibration (-30..30 cm, 1 cm steps) with only some of its points: all, no ground
(LiDAR z > -1.4 m), ground only, near (< 15 m) or far, and the left or right half of the image. A selection that
removed the cause of the bias would bring every frame's peak near 0; a peak at +-30 cm is the sweep's end (no peak).

    python examples/z_bias.py --data ../shared/data/kitti_object/training --ids 000001 000002 000003 000004 000005

With ``--edges`` it also prints, per frame, where the depth-edge cue (:func:`kcalib.refine.edge_alignment`, an
independent measure of fit) peaks along Z, alone and added to NMI (each scaled to 0..1 over the sweep): if both cues
agreed on every frame, the scan itself would be displaced.

With ``--motion`` it also tries a model of the scan being taken while the car drives: each point moved along the
LiDAR's forward axis by ``skew * azimuth``, and prints, per frame, the skew NMI likes best and the Z peak there.
With a clockwise sweep (Velodyne's, and what these frames prefer; KITTI's readme says counter-clockwise) and the
cameras firing when it faces forward, undoing the motion of a car driving forward at ``v`` m/s takes
``skew = -v / omega`` (10 m/s at 10 Hz: -0.16 m/rad).

With ``--deskew-speed V`` it also prints the Z peaks of the frames deskewed as if the car had driven forward at
``V`` m/s (:func:`kcalib.geometry.deskew_points`, clockwise): how far an unknown motion of the car during the sweep
can move a frame's Z.

With ``--focal`` it also sweeps the focal length (``fx`` and ``fy`` scaled by 0.97..1.03, the extrinsic at the
calibration) and prints where each frame's NMI peaks: a radial scale, which a Z shift imitates on near points.

With ``--subsets`` it also asks whether Z comes right as frames are added: each frame's NMI is scored on a grid of Z
(1 cm) and pitch (rx, 0.1 deg), and for every subset of ``k`` frames (400 drawn at random where there are more) the
mean of their scores, which is :class:`~kcalib.refine.RigObjective`'s rig score along that slice, peaks at some Z.
It prints, per ``k``, the mean absolute and the mean signed peak, with the pitch at the calibration and free. Noise
shrinks as frames are added; a bias shared by the frames stays.
"""

from __future__ import annotations

import argparse
import itertools
import random
from dataclasses import replace

import torch

from kcalib.data import Frame, open_frames
from kcalib.geometry import deskew_points, sweep_time_offsets
from kcalib.refine import RigObjective, edge_alignment, prepare_frame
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


def edge_z_peaks(frame: Frame, blur_px: float, offsets: torch.Tensor) -> tuple[float, float]:
    """Z peak of the depth-edge cue, and of it plus NMI (each scaled to 0..1 over the sweep)."""
    xi = torch.zeros(len(offsets), 6)
    xi[:, 2] = offsets
    poses = perturb(frame.T_cam_lidar, xi)
    edges = edge_alignment(prepare_frame(frame), poses)
    nmi = RigObjective([frame], frame.T_cam_lidar).scores(poses, blur_px)[:, 0]
    unit = lambda v: (v - v.min()) / (v.max() - v.min()).clamp_min(1e-12)  # noqa: E731
    return float(offsets[int(edges.argmax())]), float(offsets[int((unit(edges) + unit(nmi)).argmax())])


def with_motion_skew(frame: Frame, skew: float) -> Frame:
    """The frame with each point moved by ``skew * azimuth`` metres along the LiDAR's forward (x) axis."""
    points = frame.points.clone()
    points[:, 0] += skew * torch.atan2(points[:, 1], points[:, 0])
    return Frame(frame.image, points, frame.K, frame.T_cam_lidar, frame.name)


def best_skew(frame: Frame, blur_px: float, offsets: torch.Tensor, skews: torch.Tensor) -> tuple[float, float]:
    """The skew whose best Z pose scores highest, and that Z."""
    xi = torch.zeros(len(offsets), 6)
    xi[:, 2] = offsets
    best = (-1.0, 0.0, 0.0)
    for skew in skews.tolist():
        moved = with_motion_skew(frame, skew)
        scores = RigObjective([moved], frame.T_cam_lidar).scores(perturb(frame.T_cam_lidar, xi), blur_px)[:, 0]
        if float(scores.max()) > best[0]:
            best = (float(scores.max()), skew, float(offsets[int(scores.argmax())]))
    return best[1], best[2]


def focal_peak(frame: Frame, blur_px: float, scales: torch.Tensor) -> float:
    """The focal-length scale at which the frame's NMI (at its calibration) peaks."""
    values = []
    for scale in scales.tolist():
        K = frame.K.clone()
        K[0, 0] *= scale
        K[1, 1] *= scale
        scaled = Frame(frame.image, frame.points, K, frame.T_cam_lidar, frame.name)
        values.append(float(RigObjective([scaled], frame.T_cam_lidar).scores(frame.T_cam_lidar[None], blur_px)[0, 0]))
    return float(scales[int(torch.tensor(values).argmax())])


def z_pitch_scores(frame: Frame, blur_px: float, offsets: torch.Tensor, pitches: torch.Tensor) -> torch.Tensor:
    """``(len(offsets), len(pitches))`` NMI of the frame on a grid of Z (metres) and rx (radians) at its calibration."""
    z, rx = torch.meshgrid(offsets, pitches, indexing="ij")
    xi = torch.zeros(z.numel(), 6)
    xi[:, 2], xi[:, 3] = z.flatten(), rx.flatten()
    objective = RigObjective([frame], frame.T_cam_lidar)
    with torch.no_grad():
        scores = torch.cat([objective.scores(perturb(frame.T_cam_lidar, x), blur_px)[:, 0] for x in xi.split(256)])
    return scores.view(len(offsets), len(pitches))


def subset_peaks(scores: torch.Tensor, offsets: torch.Tensor, k: int, most: int = 400, seed: int = 0):
    """Z peaks of the mean score of frame subsets of size ``k``: ``(pitch at 0, pitch free)`` lists, in metres.

    ``scores`` ``(F, Z, P)`` from :func:`z_pitch_scores` with the middle pitch at 0; every subset, or ``most`` drawn
    at random where there are more.
    """
    frames = range(len(scores))
    subsets = list(itertools.combinations(frames, k))
    if len(subsets) > most:
        rng = random.Random(seed)
        subsets = [tuple(rng.sample(frames, k)) for _ in range(most)]
    middle = scores.shape[2] // 2
    fixed, free = [], []
    for subset in subsets:
        mean = scores[list(subset)].mean(0)
        fixed.append(float(offsets[int(mean[:, middle].argmax())]))
        free.append(float(offsets[int(mean.max(1).values.argmax())]))
    return fixed, free


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--ids", nargs="+", required=True)
    parser.add_argument("--blur", type=float, default=1.0)
    parser.add_argument("--edges", action="store_true", help="also the Z peaks of the edges and NMI + edges")
    parser.add_argument("--motion", action="store_true", help="also fit a motion skew per frame (-0.5..0.5 m/rad)")
    parser.add_argument("--focal", action="store_true", help="also find each frame's best focal-length scale")
    parser.add_argument("--deskew-speed", type=float, help="also the Z peaks deskewed for driving forward at this m/s")
    parser.add_argument("--subsets", action="store_true", help="also the Z peak of the frames' mean score, per count")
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
    if args.edges:
        both = [edge_z_peaks(f, args.blur, offsets) for f in frames]
        for k, name in enumerate(("depth edges", "NMI + edges")):
            peaks = [100 * b[k] for b in both]
            mean = sum(map(abs, peaks)) / len(peaks)
            print(f"{name:>12} " + " ".join(f"{p:8.0f}" for p in peaks) + f"  {mean:11.1f}")
    if args.motion:
        fits = [best_skew(f, args.blur, offsets, torch.linspace(-0.5, 0.5, 21)) for f in frames]
        print(f"{'best skew':>12} " + " ".join(f"{s:8.2f}" for s, _ in fits) + "  m/rad")
        peaks = [100 * z for _, z in fits]
        mean = sum(map(abs, peaks)) / len(peaks)
        print(f"{'Z there':>12} " + " ".join(f"{p:8.0f}" for p in peaks) + f"  {mean:11.1f}")

    if args.deskew_speed is not None:
        forward = torch.tensor([args.deskew_speed, 0.0, 0.0])
        peaks = []
        for f in frames:
            deskewed = deskew_points(f.points, forward, torch.zeros(3), sweep_time_offsets(f.points))
            peaks.append(100 * z_peak(replace(f, points=deskewed), args.blur, offsets))
        mean = sum(map(abs, peaks)) / len(peaks)
        print(f"{f'{args.deskew_speed:g} m/s':>12} " + " ".join(f"{p:8.0f}" for p in peaks) + f"  {mean:11.1f}")
    if args.focal:
        peaks = [focal_peak(f, args.blur, torch.linspace(0.97, 1.03, 31)) for f in frames]
        print(f"{'focal x':>12} " + " ".join(f"{p:8.3f}" for p in peaks))
    if args.subsets:
        pitches = torch.deg2rad(torch.linspace(-0.4, 0.4, 9))
        scores = torch.stack([z_pitch_scores(f, args.blur, offsets, pitches) for f in frames])
        print("Z peak (cm) of the mean score of k frames: mean |peak| and mean peak over the subsets")
        print(f"{'k':>3} {'subsets':>8} {'pitch 0: |Z|':>13} {'Z':>6} {'pitch free: |Z|':>16} {'Z':>6}")
        mean_abs = lambda v: 100 * sum(map(abs, v)) / len(v)  # noqa: E731
        mean = lambda v: 100 * sum(v) / len(v)  # noqa: E731
        for k in range(1, len(frames) + 1):
            fixed, free = subset_peaks(scores, offsets, k)
            print(
                f"{k:3d} {len(fixed):8d} {mean_abs(fixed):13.1f} {mean(fixed):+6.1f} {mean_abs(free):16.1f} "
                f"{mean(free):+6.1f}"
            )


if __name__ == "__main__":
    main()
