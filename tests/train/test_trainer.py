import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from kcalib import CalibDNN
from kcalib.cli import main as cli_main
from kcalib.models.calibdnn import CalibDNNConfig
from kcalib.train import preset, train

TINY = dict(
    model=CalibDNNConfig(image_size=(48, 160), width=4, aggregation_pool=1, head_grid=(1, 2), densify_kernel=3),
    num_scenes=3,
    val_scenes=1,
    samples_per_epoch=8,
    val_samples=4,
    epochs=2,
    batch_size=2,
    lr_step=1,
    device="cpu",
)


def tiny_config(**overrides):
    return preset("cpu-small", **{**TINY, **overrides})


def weights(path):
    return CalibDNN.load(path).state_dict()


def test_training_writes_metrics_and_a_loadable_model(tmp_path):
    final = train(tiny_config(), tmp_path / "run")
    assert final == tmp_path / "run" / "model.pt"
    model = CalibDNN.load(final)
    assert model.config.image_size == (48, 160)
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert float(rows[0]["lr"]) == pytest.approx(5e-4) and float(rows[1]["lr"]) == pytest.approx(2.5e-4)
    for key in (
        "loss",
        "transformation",
        "depth",
        "point_cloud",
        "val_angle_deg",
        "val_translation_m",
        "samples_per_s",
    ):
        assert float(rows[-1][key]) >= 0.0
    assert float(rows[0]["val_input_angle_deg"]) > 1.0
    # A training checkpoint loads as a model too (its weights are those of the final model).
    from_state = CalibDNN.load(tmp_path / "run" / "last.pt").state_dict()
    assert all(torch.equal(from_state[k], model.state_dict()[k]) for k in from_state)
    with pytest.raises(FileExistsError, match="already holds a run"):
        train(tiny_config(), tmp_path / "run")


def test_kill_and_resume_gives_the_same_weights(tmp_path):
    straight = train(tiny_config(), tmp_path / "straight")
    # Stop mid-epoch 2 (step 6 of 8), then resume from the checkpoint written at that step.
    train(tiny_config(), tmp_path / "split", max_steps=6)
    resumed = train(tiny_config(), tmp_path / "split", resume=True)
    a, b = weights(straight), weights(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = list(csv.DictReader((tmp_path / "split" / "metrics.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]


def test_resume_without_a_run_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        train(tiny_config(), tmp_path / "none", resume=True)


def test_cli_train_and_user_errors(tmp_path, capsys):
    args = [
        "train",
        "--preset",
        "cpu-small",
        "--out",
        str(tmp_path / "cli"),
        "--epochs",
        "1",
        "--samples-per-epoch",
        "4",
        "--num-scenes",
        "2",
        "--image-size",
        "48",
        "160",
        "--batch-size",
        "2",
        "--max-steps",
        "1",
    ]
    assert cli_main(args) == 0
    assert (tmp_path / "cli" / "last.pt").exists()
    assert cli_main(args) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert cli_main([*args[:4], str(tmp_path / "bad"), *args[5:], "--set", "model.fusion_stag=1"]) == 2
    assert "unknown model setting 'model.fusion_stag'" in capsys.readouterr().err
    assert cli_main([*args[:4], str(tmp_path / "set"), *args[5:], "--set", "model.fusion_stage=4"]) == 0
    saved = torch.load(tmp_path / "set" / "last.pt", weights_only=False)["config"]
    assert saved["model"]["fusion_stage"] == 4 and saved["model"]["image_size"] == (48, 160)


@pytest.mark.skipif(sys.platform != "linux", reason="torchrun with gloo is exercised on Linux")
def test_distributed_two_cpu_processes(tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(
        "import sys\n"
        "from kcalib.train import preset\nfrom kcalib.train.trainer import train\n"
        "from tests.train.test_trainer import TINY\n"
        "train(preset('cpu-small', **TINY), sys.argv[1])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2]), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node=2",
            "--master_port=29531",
            str(script),
            str(tmp_path / "ddp"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    rows = list(csv.DictReader((tmp_path / "ddp" / "metrics.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert int(rows[-1]["step"]) == 4  # 8 samples per epoch over 2 ranks x batch 2 = 2 steps per epoch
    CalibDNN.load(tmp_path / "ddp" / "model.pt")
