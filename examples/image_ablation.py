"""Does a model use the camera image? Evaluate it on simulated test scenes with the matched image and without it.

Usage:
    python examples/image_ablation.py [--model kcalib/checkpoints/cpu-small.pt] [--scenes 40] [--samples 200]
    python examples/image_ablation.py --model kcalib/checkpoints/cpu-small-fine.pt --max-rot-deg 2  # a fine stage

The test set is the one ``kcalib eval`` builds (scenes from seed 2,000,000, fixed perturbations of seed 0). Each
sample is predicted three times: with its own image, with the image of another scene (the next sample in the batch,
a different scene) and with a uniform grey image. An axis whose error does not grow without the matched image is
learned from the depth map alone, i.e. from the simulator's scene layout, not from aligning LiDAR and camera.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from kcalib import CalibDNN
from kcalib.data import CalibrationDataset, SimulatorConfig, SyntheticFrames, collate_calibration, split_seed
from kcalib.geometry import pose_errors, vec_to_transform

VARIANTS = ("matched image", "another scene's image", "grey image")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--model", type=Path, default=Path(__file__).resolve().parents[1] / "kcalib/checkpoints/cpu-small.pt"
    )
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--max-rot-deg", type=float, default=10.0, help="test range (2 for a cpu-small-fine stage)")
    args = parser.parse_args()
    if args.scenes < 2:
        parser.error("--scenes must be >= 2 (the swapped image must come from another scene)")
    model = CalibDNN.load(args.model).eval()
    size = model.config.image_size
    scenes = SyntheticFrames(
        args.scenes,
        seed=split_seed("test"),  # the scenes of `kcalib eval` on simulated data
        config=SimulatorConfig.kitti_like(size),
    )
    frames = [scenes[i] for i in range(args.scenes)]
    fixed = CalibrationDataset(frames, max_rot_deg=args.max_rot_deg).fixed_perturbations(args.samples, seed=0)
    dataset = CalibrationDataset(frames, size, densify_kernel=model.config.densify_kernel, perturbations=fixed)
    errors: dict[str, list[torch.Tensor]] = {name: [] for name in VARIANTS}
    with torch.no_grad():
        for batch in DataLoader(dataset, batch_size=min(20, args.scenes), collate_fn=collate_calibration):
            images = (batch["image"], batch["image"].roll(1, 0), torch.full_like(batch["image"], 0.5))
            for name, image in zip(VARIANTS, images, strict=True):
                rvec, tvec = model(image, batch["depth_dense"])
                e = pose_errors(vec_to_transform(rvec, tvec) @ batch["T_init"], batch["T_cam_lidar"])
                errors[name].append(torch.stack([e.roll, e.pitch, e.yaw, 100 * e.x, 100 * e.y, 100 * e.z], 1))
    print(f"{args.model}: mean absolute error per axis over {args.samples} samples of {args.scenes} scenes")
    print(f"{'':<24}{'roll':>7}{'pitch':>7}{'yaw':>7}{'X cm':>7}{'Y cm':>7}{'Z cm':>7}")
    for name, values in errors.items():
        print(f"{name:<24}" + "".join(f"{v:7.2f}" for v in torch.cat(values).mean(0).tolist()))


if __name__ == "__main__":
    main()
