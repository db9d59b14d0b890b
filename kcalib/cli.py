"""The ``kcalib`` command line."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

TRAIN_EXAMPLES = """examples:
  kcalib train --preset cpu-small --out runs/cpu-small          # simulated data, 2 CPU cores, <= 30 min
  kcalib train --preset cpu-small --out runs/cpu-small --resume # continue a killed run where it stopped
  kcalib train --preset paper --data /data/kitti/training --out runs/paper --device cuda
  torchrun --nproc_per_node=2 -m kcalib.cli train --preset cpu-small --out runs/ddp
  kcalib train --preset cpu-small --max-rot-deg 2 --max-trans-m 0.1 --init-from runs/stage0/model.pt --out runs/stage1
"""


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from kcalib.train import TrainConfig, preset, train

    if args.resume:
        state = torch.load(Path(args.out) / "last.pt", map_location="cpu", weights_only=False)
        config = TrainConfig.from_dict(state["config"])
    else:
        overrides = {
            key: value
            for key, value in {
                "data": args.data, "epochs": args.epochs, "samples_per_epoch": args.samples_per_epoch,
                "batch_size": args.batch_size, "lr": args.lr, "weight_decay": args.weight_decay,
                "max_rot_deg": args.max_rot_deg, "max_trans_m": args.max_trans_m, "seed": args.seed,
                "device": args.device, "num_workers": args.workers, "checkpoint_every": args.checkpoint_every,
                "init_from": args.init_from, "num_scenes": args.num_scenes,
            }.items()
            if value is not None
        }  # fmt: skip
        config = preset(args.preset, **overrides)
        if args.image_size is not None:
            config = replace(config, model=replace(config.model, image_size=tuple(args.image_size)))
    final = train(config, args.out, resume=args.resume, max_steps=args.max_steps)
    print(f"wrote {final}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of every ``kcalib`` command."""
    parser = argparse.ArgumentParser(prog="kcalib", description="CalibDNN LiDAR-camera extrinsic calibration.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train a CalibDNN model", epilog=TRAIN_EXAMPLES,
                       formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--preset", default="cpu-small", help="paper or cpu-small (default)")
    p.add_argument("--out", required=True, help="output folder (metrics.csv, last.pt, model.pt)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    p.add_argument("--data", help='"synthetic", a KITTI object split, or a folder (see kcalib.data.FolderFrames)')
    p.add_argument("--epochs", type=int)
    p.add_argument("--samples-per-epoch", type=int)
    p.add_argument("--num-scenes", type=int, help="simulated training scenes")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--weight-decay", type=float, help="L2 regularisation (the paper uses it on RELLIS-3D)")
    p.add_argument("--max-rot-deg", type=float, help="miscalibration range, degrees per rotation-vector component")
    p.add_argument("--max-trans-m", type=float, help="miscalibration range, metres per translation component")
    p.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--init-from", help="initialise the weights from this model checkpoint (cascade stages)")
    p.add_argument("--seed", type=int)
    p.add_argument("--device", help="cpu, cuda or auto")
    p.add_argument("--workers", type=int, help="DataLoader workers")
    p.add_argument("--checkpoint-every", type=int, help="also checkpoint every N steps")
    p.add_argument("--max-steps", type=int, help="stop after this many optimizer steps in total")
    p.set_defaults(func=_cmd_train)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: user mistakes (missing files, bad values) print one line and exit with status 2."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, FileExistsError, ValueError) as err:
        print(f"kcalib {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
