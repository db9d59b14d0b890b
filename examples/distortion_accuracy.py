"""What a lens model is worth: rig calibration of simulated frames from a distorted camera, lens known vs ignored.

The simulator renders a rig (one fixed extrinsic, no per-scene mount jitter) of the same scenes three ways: without
a lens, and through a lens (a real 4-coefficient OpenCV lens, a wide one with k3, or a fisheye).
:func:`kcalib.eval.evaluate_rig` calibrates the same fixed miscalibrations of each: the undistorted scenes, the
distorted ones with their lens (``Frame.camera``), and the distorted ones with the coefficients dropped, as a tool
without a distortion model would.

    python examples/distortion_accuracy.py [--frames 4] [--samples 6] [--lens real|wide|fisheye] [--size 600 960]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from kcalib.data import Frame, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate_rig

LENSES = {  # coefficients, model, focal as a share of the image width
    "real": ((-0.12, 0.16, 7e-4, 1.4e-3), "radtan", 0.73),  # a 1920x1200 automotive camera (k1 k2 p1 p2)
    "wide": ((-0.32, 0.12, 5e-4, -3e-4, -0.02), "radtan", 0.52),  # a wide lens with k3
    "fisheye": ((0.03, -0.01, 0.002, -0.0005), "fisheye", 0.30),  # Kannala-Brandt k1..k4
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--samples", type=int, default=6)
    parser.add_argument("--lens", choices=sorted(LENSES), default="real")
    parser.add_argument("--size", type=int, nargs=2, default=(600, 960), metavar=("H", "W"))
    parser.add_argument("--max-rot-deg", type=float, default=2.0)
    parser.add_argument("--max-trans-m", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    coefficients, model, focal_share = LENSES[args.lens]
    config = SimulatorConfig(
        image_size=tuple(args.size),
        focal=focal_share * args.size[1],
        distortion=coefficients,
        camera_model=model,
        mount_rot_deg=0.0,
        lever_arm_m=0.0,
        focal_jitter=0.0,
        elevation_deg=(10.0, -25.0),
    )
    runs = {}
    for name, cfg in (("no lens", replace(config, distortion=None)), ("lens known", config)):
        source = SyntheticFrames(args.frames, seed=1000 + args.seed, config=cfg)
        runs[name] = [source[i] for i in range(len(source))]
    runs["lens ignored"] = [Frame(f.image, f.points, f.K, f.T_cam_lidar, f.name) for f in runs["lens known"]]
    print(
        f"{args.frames} simulated {args.size[1]}x{args.size[0]} frames, {model} lens {coefficients}, "
        f"{args.samples} starts within +-{args.max_rot_deg} deg / +-{args.max_trans_m} m"
    )
    columns = ("roll", "pitch", "yaw", "X cm", "Y cm", "Z cm")
    print(f"{'camera':>18} " + " ".join(f"{c:>6}" for c in columns) + f" {'success':>8} {'s':>5}")
    for name, frames in runs.items():
        report = evaluate_rig(frames, args.samples, args.max_rot_deg, args.max_trans_m, args.seed, single_frame=False)
        for label in ("initial", "multi_frame"):
            s = report.summary[label]
            title = f"{name} start" if label == "initial" else name
            print(
                f"{title:>18} {s['roll_deg']:6.2f} {s['pitch_deg']:6.2f} {s['yaw_deg']:6.2f} {100 * s['x_m']:6.2f} "
                f"{100 * s['y_m']:6.2f} {100 * s['z_m']:6.2f} {s['success_1deg_5cm']:8.0%} "
                f"{report.seconds_per_refinement if label != 'initial' else 0.0:5.1f}"
            )


if __name__ == "__main__":
    main()
