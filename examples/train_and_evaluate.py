"""Train a small CalibDNN on simulated scenes, then evaluate it and plot the paper's figures.

Usage:
    python examples/train_and_evaluate.py --out runs/example [--fast]

``--fast`` shrinks everything (a few scenes, tiny network, two short epochs) so the script finishes in about a
minute; without it, it trains the ``cpu-small`` preset (about half an hour on 2 CPU cores).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from kcalib import CalibDNN
from kcalib.data import CalibrationDataset
from kcalib.eval import evaluate, format_table, plot_error_histograms, plot_error_vs_miscalibration, save_report
from kcalib.train import load_frames, preset, train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--fast", action="store_true")
    args = parser.parse_args()

    config = preset("cpu-small")
    if args.fast:
        tiny = replace(config.model, image_size=(48, 160), width=4, head_grid=(1, 2))
        config = replace(
            config, model=tiny, num_scenes=3, val_scenes=1, samples_per_epoch=8, val_samples=4, epochs=2, batch_size=2
        )
    model = CalibDNN.load(train(config, args.out / "train"))

    # A fixed test set on held-out simulated scenes (the validation scenes of the run).
    frames = load_frames(config, validation=True)
    fixed = CalibrationDataset(frames).fixed_perturbations(8 if args.fast else 200, seed=123)
    test = CalibrationDataset(
        frames, config.model.image_size, densify_kernel=config.model.densify_kernel, perturbations=fixed
    )
    report = evaluate(model, test)
    print(format_table(report))
    save_report(report, args.out / "eval")
    plot_error_vs_miscalibration(report, args.out / "eval" / "error_vs_miscalibration.png")
    plot_error_histograms(report, args.out / "eval" / "error_histograms.png")
    print(f"wrote {args.out / 'eval'}")


if __name__ == "__main__":
    main()
