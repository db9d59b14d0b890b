import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("frame", ["synthetic", "kitti"])
def test_render_depth_example_runs(frame, tmp_path):
    from tests.conftest import SHARED_DATA

    args = [sys.executable, str(ROOT / "examples" / "render_depth.py"), "--out", str(tmp_path / "d.png")]
    if frame == "kitti":
        if not (SHARED_DATA / "kitti_object" / "training").is_dir():
            pytest.skip(f"real KITTI sample data not found under {SHARED_DATA}")
        args += ["--frame", str(SHARED_DATA / "kitti_object" / "training")]
    else:
        args += ["--frame", str(tmp_path / "none")]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "d.png").stat().st_size > 1000
    assert "pitch error 0.05 deg" in done.stdout
    again = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert again.returncode != 0 and "exists" in again.stderr


def test_train_and_evaluate_example_fast(tmp_path):
    script = ROOT / "examples" / "train_and_evaluate.py"
    done = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path), "--fast"], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "predicted" in done.stdout and (tmp_path / "eval" / "error_histograms.png").exists()


def test_calibrate_kitti_example(tmp_path):
    from tests.conftest import SHARED_DATA

    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found under {SHARED_DATA}")
    from kcalib import CalibDNN, CalibDNNConfig

    model = tmp_path / "tiny.pt"
    CalibDNN(CalibDNNConfig(image_size=(48, 160), width=4, aggregation_pool=1, head_grid=(1, 2))).save(model)
    done = subprocess.run(
        [
            *(sys.executable, str(ROOT / "examples" / "calibrate_kitti.py"), "--split", str(split)),
            *("--model", str(model), "--ids", "000001", "000002", "000003"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    labels = [line.split(":")[0].strip() for line in lines[:3]]
    assert labels == ["start", "network on training/000001", "rig, 3 frames"]
    assert lines[3].startswith("rig calibration: ")


def test_scene_sensitivity_example_runs(tmp_path):
    script = ROOT / "examples" / "scene_sensitivity.py"
    args = [sys.executable, str(script), "--sim-frames", "2", "--kitti", str(tmp_path / "none")]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    row = next(line for line in done.stdout.splitlines() if line.startswith("simulated (2 scenes)"))
    values = [float(v.rstrip("%")) for v in row.split(")")[1].split()]
    assert len(values) == 6 and all(0.0 <= v <= 100.0 for v in values) and max(values) > 0


def test_image_ablation_example_runs(tmp_path):
    from kcalib import CalibDNN, CalibDNNConfig

    model = tmp_path / "tiny.pt"
    CalibDNN(CalibDNNConfig(image_size=(48, 160), width=4, aggregation_pool=1, head_grid=(1, 2))).save(model)
    args = [
        sys.executable,
        str(ROOT / "examples" / "image_ablation.py"),
        "--model",
        str(model),
        "--scenes",
        "2",
        "--samples",
        "4",
        "--max-rot-deg",
        "2",
    ]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line for line in done.stdout.splitlines() if line.startswith(("matched", "another", "grey"))]
    assert len(rows) == 3 and all(len(row.split()) >= 8 for row in rows)


def test_offset_sweep_example_finds_the_true_offset():
    script = ROOT / "examples" / "offset_sweep.py"
    args = [sys.executable, str(script), "--frames", "1", "--steps", "5", "--max-offset", "0.2"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "best offset of the summed score: +0.0 cm" in done.stdout


@pytest.mark.slow
def test_cuda_check_runs_on_the_cpu():
    """benchmarks/cuda_check.py is only run when a GPU is lent; running it here on the CPU keeps it from rotting."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "cuda_check.py"), "--device", "cpu", "--quick"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT / "benchmarks",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    table = done.stdout.splitlines()
    for op in ("lidar_to_pixels lens", "soft_depth_map fwd+bwd", "calibrate()", "train_step paper preset", "simulator"):
        row = next(line for line in table if line.startswith(op))
        assert "nan" not in row
    assert "0.00e+00" in next(line for line in table if line.startswith("depth_map lens"))  # CPU against itself


def test_z_bias_example_prints_a_peak_per_frame_and_selection():
    from tests.conftest import SHARED_DATA

    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found under {SHARED_DATA}")
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "z_bias.py"), "--data", str(split), "--ids", "000001", "--edges"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line.split() for line in done.stdout.splitlines()[2:]]
    assert len(rows) == 9 and rows[0][:2] == ["all", "13"]  # 000001's NMI puts Z 13 cm off its calibration
    assert rows[-2][:3] == ["depth", "edges", "16"] and rows[-1][:4] == ["NMI", "+", "edges", "14"]  # edges 16 cm


def test_z_bias_example_subsets_average_the_frames_scores():
    from tests.conftest import SHARED_DATA

    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found under {SHARED_DATA}")
    script = str(ROOT / "examples" / "z_bias.py")
    done = subprocess.run(
        [sys.executable, script, "--data", str(split), "--ids", "000001", "000002", "--subsets"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    peaks = [float(v) for v in next(line for line in lines if line.split()[0] == "all").split()[1:3]]
    table = [line.split() for line in lines[lines.index(next(x for x in lines if x.startswith("  k "))) + 1 :]]
    assert [row[:2] for row in table] == [["1", "2"], ["2", "1"]]
    # One frame at a time, the pitch at the calibration: the same peaks as the sweep of all points (13, -7 cm).
    assert float(table[0][2]) == pytest.approx(sum(map(abs, peaks)) / 2) and float(table[0][3]) == sum(peaks) / 2
    assert abs(float(table[1][2])) <= 30 and float(table[1][4]) != float(table[0][4])  # both frames move the peak


@pytest.mark.slow
def test_camera_rig_example_sees_translation_with_cameras_around():
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "camera_rig.py"), "--samples", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line.split() for line in done.stdout.splitlines() if line.strip().startswith("multi_frame")]
    forward, around = (float(row[8]) for row in rows)  # the "trans" column, cm
    assert around < forward, done.stdout


@pytest.mark.slow
def test_camera_rig_example_compares_the_rotation_grid_from_the_paper_range():
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "camera_rig.py"),
            "--paper-range",
            "--samples",
            "2",
            "--veto-restarts",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert sum(line.startswith("scene 300, grid") for line in lines) == 2, done.stdout
    totals = [line.split() for line in lines if line.startswith("all")]
    rates = {words[4].rstrip(":"): float(words[6].rstrip("%,")) for words in totals}
    # seed 0 starts 10 deg off; without the restarts after a false maximum only the grid brings it in
    assert rates["on"] > rates["off"], done.stdout


@pytest.mark.slow
def test_check_uncertainty_example_compares_each_axis_error_with_its_uncertainty():
    from tests.conftest import SHARED_DATA

    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found under {SHARED_DATA}")
    script = str(ROOT / "examples" / "check_uncertainty.py")
    args = ["--data", str(split), "--ids", "000001", "000002", "000003", "--samples", "1"]
    done = subprocess.run([sys.executable, script, *args], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    run = lines[2].split()[1:]
    pairs = [tuple(float(v) for v in cell.split("/")) for cell in run]
    reported = next(i for i, line in enumerate(lines) if line.startswith("the uncertainty reported"))
    medians = [float(v) for v in lines[reported + 1].split()]
    assert any(line.startswith("the spread with the other axes held") for line in lines[reported:])
    assert len(pairs) == 6 and all(u > 0 for _, u in pairs)
    # One run: the median ratio is that run's abs(error) / uncertainty on each axis (both printed to 0.01).
    for (e, u), median in zip(pairs, medians, strict=True):
        assert (abs(e) - 0.005) / (u + 0.005) - 0.01 <= median <= (abs(e) + 0.005) / max(u - 0.005, 1e-9) + 0.01
