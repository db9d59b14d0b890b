import json
import math
from pathlib import Path

import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig
from kcalib.cli import main
from kcalib.data import write_calibration
from kcalib.eval import winner_kind
from tests.conftest import SHARED_DATA

SIZE = (48, 160)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    CalibDNN(CalibDNNConfig(image_size=SIZE, width=4, aggregation_pool=1, head_grid=(1, 2), densify_kernel=3)).save(
        path
    )
    return path


def test_help_of_every_command(capsys):
    for command in ("train", "eval", "demo", "calibrate", "synth", "cascade"):
        with pytest.raises(SystemExit) as done:
            main([command, "--help"])
        assert done.value.code == 0
        assert "example" in capsys.readouterr().out


def test_demo(tmp_path, model_path, capsys):
    assert main(["demo", "--model", str(model_path), "--out", str(tmp_path), "--seed", "1", "--frames", "2"]) == 0
    out = capsys.readouterr().out
    assert "initial" in out and "predicted" in out and "demo_overlay.png" in out and "demo_edges.png" in out
    assert "rig calibration over 2 frames of this rig" in out and "the rig calibration, ground truth" in out
    assert (tmp_path / "demo_overlay.png").stat().st_size > 5000
    assert json.loads((tmp_path / "demo_calibration.json").read_text())["T_cam_lidar"]["child_frame"] == "lidar"
    assert main(["demo", "--model", str(model_path), "--out", str(tmp_path)]) == 2  # refuses to overwrite
    assert "--force" in capsys.readouterr().err
    assert main(["demo", "--model", str(model_path), "--out", str(tmp_path / "alone"), "--frames", "0"]) == 0
    out = capsys.readouterr().out
    assert "rig calibration" not in out and "the network, ground truth" in out
    assert main(["demo", "--model", str(model_path), "--out", str(tmp_path / "x"), "--frames", "-1"]) == 2
    assert "--frames must be >= 0" in capsys.readouterr().err


def test_eval_writes_report_and_reuses_perturbations(tmp_path, model_path, capsys):
    args = ["eval", "--model", str(model_path), "--scenes", "2", "--samples", "4", "--out", str(tmp_path / "a")]
    assert main(args) == 0
    assert "ms per frame" in capsys.readouterr().out
    for name in (
        "metrics.json",
        "samples.csv",
        "perturbations.csv",
        "error_vs_miscalibration.png",
        "error_histograms.png",
    ):
        assert (tmp_path / "a" / name).exists()
    again = [
        "eval",
        "--model",
        str(model_path),
        "--scenes",
        "2",
        "--out",
        str(tmp_path / "b"),
        "--perturbations",
        str(tmp_path / "a" / "perturbations.csv"),
    ]
    assert main(again) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["initial"] == b["initial"] and a["predicted"]["angle_mean_deg"] == pytest.approx(
        b["predicted"]["angle_mean_deg"]
    )


@pytest.mark.slow
def test_eval_with_per_frame_refinement(tmp_path, model_path, capsys):
    args = ["eval", "--model", str(model_path), "--scenes", "1", "--samples", "2", "--out", str(tmp_path)]
    assert main(args) == 0
    plain = json.loads((tmp_path / "metrics.json").read_text())["predicted"]
    capsys.readouterr()
    refined = [*args, "--refine", "--refine-scales", "4", "2", "--refine-steps", "5", "--force"]
    assert main(refined) == 0
    assert "per-frame nmi refinement at scales [4.0, 2.0]" in capsys.readouterr().out
    after = json.loads((tmp_path / "metrics.json").read_text())["predicted"]
    assert after["angle_mean_deg"] != pytest.approx(plain["angle_mean_deg"])  # the refinement moved the estimates
    assert main([*refined, "--no-network"]) == 0
    assert "no network (input size of" in capsys.readouterr().out
    alone = json.loads((tmp_path / "metrics.json").read_text())["predicted"]
    assert alone["angle_mean_deg"] != pytest.approx(after["angle_mean_deg"])  # started from T_init, not the model
    assert main([*args, "--no-network", "--force"]) == 2
    assert "--no-network needs --refine" in capsys.readouterr().err
    assert main([*refined, "--refine-scales", "4", "-1"]) == 2
    assert "scales must be" in capsys.readouterr().err


def test_cli_choices_are_the_library_ones():
    from kcalib.cli import _parser
    from kcalib.refine import AXES, OBJECTIVES, search

    assert set(_parser.REFINE_OBJECTIVES) == set(OBJECTIVES)
    assert _parser.CHECK_AXES == AXES
    assert (_parser.VETO_RESTARTS, _parser.RESTART_POSES) == (search.VETO_RESTARTS, search.RESTART_POSES)


def test_cascade_joins_models_and_evaluates(tmp_path, model_path, capsys):
    from kcalib.models import Cascade

    out = tmp_path / "cascade.pt"
    assert main(["cascade", str(model_path), str(model_path), "--out", str(out)]) == 0
    assert "2 stages" in capsys.readouterr().out and len(Cascade.load(out)) == 2
    assert main(["cascade", str(model_path), "--out", str(out)]) == 2  # refuses to overwrite
    assert main(["eval", "--model", str(out), "--scenes", "2", "--samples", "2", "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e" / "metrics.json").exists()


def test_synth_then_calibrate_a_folder_per_frame(tmp_path, model_path, capsys):
    assert main(["synth", "--frames", "2", "--image-size", "48", "160", "--out", str(tmp_path / "sim")]) == 0
    split = tmp_path / "sim"
    init = write_calibration(
        tmp_path / "init.json", torch.eye(4)[[1, 2, 0, 3]] * torch.tensor([-1.0, -1.0, 1.0, 1.0])[:, None]
    )
    args = [
        "calibrate",
        "--image",
        str(split / "image_2"),
        "--points",
        str(split / "velodyne"),
        "--calib",
        str(split / "calib" / "000000.txt"),
        "--init",
        str(init),
        "--model",
        str(model_path),
        "--per-frame",
        "--out",
        str(tmp_path / "result"),
    ]
    assert main(args) == 0
    for stem in ("000000", "000001"):
        for ext in ("json", "yaml", "txt"):
            assert (tmp_path / "result" / f"{stem}_T_cam_lidar.{ext}").exists()
        assert (tmp_path / "result" / f"{stem}_overlay.png").exists()
    capsys.readouterr()
    assert main(args + ["--no-network"]) == 2
    assert "--per-frame" in capsys.readouterr().err


@pytest.mark.slow
def test_calibrate_real_kitti_folder_gives_one_rig_extrinsic_and_its_check(tmp_path, model_path, capsys):
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found at {split}")
    folder = tmp_path / "frames"
    for sub, suffix in (("image_2", ".png"), ("velodyne", ".bin")):
        (folder / sub).mkdir(parents=True)
        for stem in ("000001", "000002"):
            (folder / sub / f"{stem}{suffix}").symlink_to(split / sub / f"{stem}{suffix}")
    args = [
        "calibrate",
        "--image",
        str(folder / "image_2"),
        "--points",
        str(folder / "velodyne"),
        "--calib",
        str(split / "calib" / "000001.txt"),
        "--model",
        str(model_path),
        "--out",
        str(tmp_path / "r"),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "one extrinsic from 2 frame(s)" in out and "winner:" in out and "tz:" in out
    assert "read it as a lower bound" in out  # what the +- of the check's lines is, and is not
    record = json.loads((tmp_path / "r" / "T_cam_lidar.json").read_text())
    rig = record["rig_calibration"]
    # Two frames keep the translation at the start: the output says the check's "ok" there is no proof.
    kept = rig["translation_axes_kept_at_start"] == ["tx", "ty", "tz"]
    assert ("tx, ty, tz stayed at the start (not searched from these frames)" in out) == kept
    assert rig["frames"] == ["000001", "000002"] and set(rig["verdicts"]) == {"tx", "ty", "tz", "rx", "ry", "rz"}
    assert rig["score"] >= rig["start_score"]  # never a pose the score rates below the start
    assert any(name.startswith("network on") for name in rig["candidates"])
    check = json.loads((tmp_path / "r" / "check.json").read_text())
    assert check["frames"] == ["000001", "000002"] and len(check["pairs"]) == 3
    for name in ("check.png", "000001_overlay.png", "000002_overlay.png", "T_cam_lidar.yaml", "T_cam_lidar.txt"):
        assert (tmp_path / "r" / name).exists()
    assert main(args) == 2  # outputs are not overwritten without --force
    capsys.readouterr()
    # The result file is a whole calibration (K with the extrinsic): kcalib check takes it with the same inputs.
    check = ["check", "--image", str(folder / "image_2"), "--points", str(folder / "velodyne")]
    assert main([*check, "--calib", str(tmp_path / "r" / "T_cam_lidar.yaml"), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("kcalib check: 2 frame(s) of ") and "tz:" in out
    assert main([*check, "--out", str(tmp_path / "c2")]) == 2  # --calib is needed with --image / --points


def test_calibrate_takes_a_kitti_calib_folder_and_init_from_a_kitti_file(tmp_path, model_path, capsys):
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found at {split}")
    from kcalib.data import KittiObjectFrames

    args = [
        "calibrate",
        "--image",
        str(split / "image_2"),
        "--points",
        str(split / "velodyne"),
        "--calib",
        str(split / "calib"),
        "--model",
        str(model_path),
        "--per-frame",
        "--out",
        str(tmp_path / "a"),
    ]
    assert main(args) == 2  # 000000 is another day: not one rig
    assert "hold different extrinsics" in capsys.readouterr().err
    folder = tmp_path / "frames"
    for sub, suffix in (("image_2", ".png"), ("velodyne", ".bin"), ("calib", ".txt")):
        (folder / sub).mkdir(parents=True)
        (folder / sub / f"000003{suffix}").symlink_to(split / sub / f"000003{suffix}")
    init = split / "calib" / "000003.txt"  # --init with a KITTI object file means what --calib means
    args = [
        "calibrate",
        "--image",
        str(folder / "image_2"),
        "--points",
        str(folder / "velodyne"),
        "--calib",
        str(folder / "calib"),
        "--init",
        str(init),
        "--model",
        str(model_path),
        "--no-network",
        "--out",
        str(tmp_path / "b"),
    ]
    assert main(args) == 0
    record = json.loads((tmp_path / "b" / "T_cam_lidar.json").read_text())
    assert record["T_cam_lidar"]["parent_frame"] == "camera_2_rectified"
    assert "ros_static_transform_publisher" in record["T_cam_lidar"]
    truth = KittiObjectFrames(split, ids=["000003"])[0].T_cam_lidar
    if not record["rig_calibration"]["accepted"]:  # the start was kept: it is the file's own rectified extrinsic
        assert torch.allclose(torch.tensor(record["T_cam_lidar"]["matrix_row_major"]), truth, atol=1e-6)


@pytest.mark.slow
def test_check_names_the_axis_of_a_one_degree_error(tmp_path, capsys):
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found at {split}")
    from kcalib.data import read_object_calib
    from kcalib.geometry import vec_to_transform

    _, T = read_object_calib(split / "calib" / "000001.txt")
    moved = vec_to_transform(torch.tensor([0.0, math.radians(1.0), 0.0]), torch.zeros(3)) @ T
    calib = write_calibration(tmp_path / "moved.json", moved)
    ids = ["--ids", "000001", "000002", "000003"]
    assert main(["check", "--data", str(split), *ids, "--calib", str(calib), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "worst axis: ry" in out and "read it as a lower bound" in out
    check = json.loads((tmp_path / "c" / "check.json").read_text())
    assert check["worst_axis"] == "ry" and check["axes"]["ry"]["verdict"].startswith("off by about -")
    assert (tmp_path / "c" / "check.png").exists()
    assert main(["check", "--data", str(split), *ids, "--out", str(tmp_path / "c2")]) == 0
    check = json.loads((tmp_path / "c2" / "check.json").read_text())
    assert all(check["axes"][a]["verdict"] == "ok" for a in ("rx", "ry", "rz"))  # the true calibration


def test_user_errors_are_one_line(tmp_path, model_path, capsys):
    assert (
        main(
            [
                "calibrate",
                "--image",
                "missing.png",
                "--points",
                "x.bin",
                "--calib",
                str(tmp_path / "c.txt"),
                "--model",
                str(model_path),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not found" in err and "Traceback" not in err
    assert main(["demo", "--model", str(tmp_path / "none.pt")]) == 2
    assert "model checkpoint not found" in capsys.readouterr().err


@pytest.mark.slow
def test_refine_and_eval_refine_on_real_frames(tmp_path, model_path, capsys):
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip(f"real KITTI sample data not found at {split}")
    args = [
        "refine",
        "--data",
        str(split),
        "--ids",
        "000001",
        "000002",
        "--steps",
        "2",
        "--restarts",
        "1",
        "--out",
        str(tmp_path / "r"),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "curvature" in out and "restart spread" in out
    record = json.loads((tmp_path / "r" / "T_cam_lidar.json").read_text())
    assert record["refinement"]["frames"] == 2 and len(record["refinement"]["curvature"]) == 6
    args = [
        "eval-refine",
        "--data",
        str(split),
        "--samples",
        "1",
        "--steps",
        "2",
        "--no-single",
        "--model",
        str(model_path),
        "--method",
        "ascent",
        "--out",
        str(tmp_path / "e"),
    ]
    assert main(args) == 0
    metrics = json.loads((tmp_path / "e" / "refine_metrics.json").read_text())
    assert metrics["frames"] == 6 and set(metrics) >= {"initial", "network", "multi_frame"}
    args = [
        "eval-refine",
        "--data",
        str(split),
        "--ids",
        "000001",
        "000002",
        "--samples",
        "1",
        "--max-rot-deg",
        "1",
        "--max-trans-m",
        "0.05",
        "--out",
        str(tmp_path / "rig"),
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "calibrate_rig" in out and "never-worse" in out and "winners:" in out and "multi-frame misses" in out
    metrics = json.loads((tmp_path / "rig" / "refine_metrics.json").read_text())
    assert metrics["frames"] == 2 and metrics["single_frame"]["samples"] == 2
    assert 0.0 <= metrics["multi_frame"]["never_worse"] <= 1.0 and sum(metrics["winners"].values()) == 1
    (run,) = metrics["runs"]
    assert winner_kind(run["winner"]) in metrics["winners"]
    assert set(run) >= {"start", "result", "result_score", "truth_score", "miss", "T_cam_lidar"}


def test_shipped_checkpoints_match_their_presets():
    from dataclasses import asdict

    from kcalib.models import DEFAULT_MODEL
    from kcalib.train import preset

    assert DEFAULT_MODEL.name == "cpu-small-late.pt"
    for name in ("cpu-small", "cpu-small-fine", "cpu-small-late"):
        model = CalibDNN.load(DEFAULT_MODEL.with_name(f"{name}.pt"))
        assert asdict(model.config) == asdict(preset(name).model)


@pytest.mark.slow
def test_calibrate_a_distorted_rig_started_at_the_truth_stays_there(tmp_path):
    """Issue 14's goal: through the lens, the truth is kept within 0.1 deg / 1 cm."""
    import json

    import numpy as np
    import yaml
    from skimage import io

    from kcalib.data import SimulatorConfig, SyntheticFrames
    from kcalib.geometry import pose_errors

    rig = {"mount_rot_deg": 0.0, "lever_arm_m": 0.0, "focal_jitter": 0.0, "elevation_deg": (10.0, -25.0)}
    config = SimulatorConfig(image_size=(300, 480), focal=350.0, distortion=(-0.12, 0.16, 7e-4, 1.4e-3), **rig)
    frames = [SyntheticFrames(3, seed=2000, config=config)[i] for i in range(3)]
    (tmp_path / "images").mkdir()
    (tmp_path / "scans").mkdir()
    for i, frame in enumerate(frames):
        pixels = (frame.image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        io.imsave(tmp_path / "images" / f"{i:04d}.png", pixels, check_contrast=False)
        np.save(tmp_path / "scans" / f"{i:04d}.npy", frame.points.numpy())
    T = frames[0].T_cam_lidar
    calib = {
        "K": frames[0].K.flatten().tolist(),
        "D": list(config.distortion),
        "model": "plumb_bob",
        "T_cam_lidar": T.flatten().tolist(),
    }
    (tmp_path / "calib.yaml").write_text(yaml.safe_dump(calib))
    assert (
        main(
            [
                "calibrate",
                "--image",
                str(tmp_path / "images"),
                "--points",
                str(tmp_path / "scans"),
                "--calib",
                str(tmp_path / "calib.yaml"),
                "--no-network",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 0
    )
    result = torch.tensor(
        json.loads((tmp_path / "out" / "T_cam_lidar.json").read_text())["T_cam_lidar"]["matrix_row_major"]
    )
    e = pose_errors(result.double(), T.double())
    assert float(e.angle) <= 0.1 and float(e.translation) <= 0.01


@pytest.mark.slow
def test_eval_check_names_each_rotation_moved_by_one_degree_on_real_frames(tmp_path, capsys):
    """Issue 13's goal for ``kcalib check``, on the rotation axes of 3 real KITTI frames."""
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip("../shared/data is not here")
    args = ["eval-check", "--data", str(split), "--ids", "000001", "000002", "000003", "--out", str(tmp_path)]
    assert main([*args, "--axes", "rx", "ry", "rz"]) == 0
    assert "named as the worst: 6 of 6" in capsys.readouterr().out
    record = json.loads((tmp_path / "check_eval.json").read_text())
    assert all(record["truth_verdicts"][axis] == "ok" for axis in ("rx", "ry", "rz")), record["truth_verdicts"]
    assert [m["axis"] for m in record["moves"]] == ["rx", "rx", "ry", "ry", "rz", "rz"]
    assert main([*args, "--axes", "rx"]) == 2  # the report exists: not overwritten without --force


@pytest.mark.slow
def test_eval_refine_takes_the_cameras_of_one_rig(tmp_path, capsys):
    keyframe = SHARED_DATA / "nuscenes_keyframe"
    if not keyframe.is_dir():
        pytest.skip("../shared/data is not here")
    args = ["eval-refine", "--data", str(keyframe), "--camera-rig", "--samples", "1", "--no-single"]
    args += ["--max-rot-deg", "1", "--max-trans-m", "0.05", "--out", str(tmp_path)]
    assert main(args) == 0
    assert "6 cameras of one rig (errors of CAM_FRONT's extrinsic)" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "refine_metrics.json").read_text())
    assert metrics["frames"] == 6 and metrics["camera_rig"] and metrics["multi_frame"]["samples"] == 1
    assert main([*args, "--method", "ascent", "--force"]) == 2
    assert "--camera-rig needs --method rig" in capsys.readouterr().err


def test_data_of_mixed_calibrations_needs_camera_rig(tmp_path, capsys):
    keyframe = SHARED_DATA / "nuscenes_keyframe"
    if not keyframe.is_dir():
        pytest.skip("../shared/data is not here")
    for command in ("calibrate", "check"):
        assert main([command, "--data", str(keyframe), "--out", str(tmp_path / command)]) == 2
        assert "6 different calibrations; give --camera-rig" in capsys.readouterr().err
    assert main(["calibrate", "--camera-rig", "--image", "x.png", "--out", str(tmp_path)]) == 2
    assert "--camera-rig needs --data" in capsys.readouterr().err


def test_check_reads_a_nuscenes_release(tmp_path, capsys):
    from tests.data.helpers import write_release

    keyframe = SHARED_DATA / "nuscenes_keyframe"
    if not keyframe.is_dir():
        pytest.skip("../shared/data is not here")
    root = tmp_path / "nuscenes"
    write_release(root, keyframe)  # two keyframes of six cameras, laid out as nuScenes ships them
    assert main(["check", "--data", str(root), "--out", str(tmp_path / "all")]) == 2
    assert "12 frames have 6 different calibrations; give --camera-rig" in capsys.readouterr().err
    args = ["check", "--data", str(root), "--ids", "CAM_FRONT", "CAM_BACK", "--camera-rig", "--pictures", "1"]
    assert main([*args, "--out", str(tmp_path / "rig")]) == 0
    check = json.loads((tmp_path / "rig" / "check.json").read_text())
    # The fixture's two keyframes share their images: the second keyframe repeats the first and is left out.
    assert len(check["frames"]) == 2 and "__CAM_FRONT__" in check["frames"][0] and "__CAM_BACK__" in check["frames"][1]
    assert len(list((tmp_path / "rig").glob("*_edges.png"))) == 1
    printed = capsys.readouterr().out
    assert "2 of 4 frames show nearly the same image as an earlier one of their camera" in printed
    assert "pictures of 1 of 2 frames (--pictures N for more" in printed


@pytest.mark.slow
def test_calibrate_a_nuscenes_release_as_one_rig_writes_each_camera_once(tmp_path, capsys):
    from kcalib.data import read_extrinsic
    from tests.data.helpers import write_release

    keyframe = SHARED_DATA / "nuscenes_keyframe"
    if not keyframe.is_dir():
        pytest.skip("../shared/data is not here")
    root = tmp_path / "nuscenes"
    to_ego = write_release(root, keyframe)
    out = tmp_path / "rig"
    args = ["calibrate", "--data", str(root), "--ids", "CAM_FRONT", "CAM_BACK", "--camera-rig", "--no-network"]
    assert main([*args, "--out", str(out)]) == 0
    written = sorted(p.name for p in out.glob("*T_cam_lidar.json"))
    assert len(written) == 2 and written[0] == "T_cam_lidar.json" and "__CAM_BACK__" in written[1], written
    front, back = read_extrinsic(out / "T_cam_lidar.json"), read_extrinsic(out / written[1])
    static_front = torch.linalg.inv(torch.tensor(to_ego["CAM_FRONT"])) @ torch.tensor(to_ego["LIDAR_TOP"])
    static_back = torch.linalg.inv(torch.tensor(to_ego["CAM_BACK"])) @ torch.tensor(to_ego["LIDAR_TOP"])
    mount = (static_back @ torch.linalg.inv(static_front)).float()
    assert torch.allclose(back, mount @ front, atol=1e-4)
    assert len(list(out.glob("*_overlay.png"))) == 4  # a picture of every frame


@pytest.mark.slow
def test_calibrate_a_camera_rig_writes_every_cameras_extrinsic(tmp_path, capsys):
    from kcalib.data import open_frames, read_extrinsic

    keyframe = SHARED_DATA / "nuscenes_keyframe"
    if not keyframe.is_dir():
        pytest.skip("../shared/data is not here")
    args = ["calibrate", "--data", str(keyframe), "--ids", "CAM_FRONT", "CAM_BACK", "--camera-rig", "--no-network"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    # The two cameras look 180 deg apart, so a rotation grid joins the candidates.
    assert "and the 3 best of a rotation grid about the start" in capsys.readouterr().out
    front, back = (read_extrinsic(tmp_path / name) for name in ("T_cam_lidar.json", "CAM_BACK_T_cam_lidar.json"))
    source = open_frames(keyframe, ids=["CAM_FRONT", "CAM_BACK"])
    truth_front, truth_back = source[0].T_cam_lidar, source[1].T_cam_lidar
    # The back camera's result is the front one's through the cameras' known relative pose.
    mount = truth_back @ torch.linalg.inv(truth_front)
    assert torch.allclose(back, mount @ front, atol=1e-4)
    assert json.loads((tmp_path / "CAM_BACK_T_cam_lidar.json").read_text())["T_cam_lidar"]["parent_frame"] == "CAM_BACK"
    assert (tmp_path / "CAM_BACK_edges.png").exists() and (tmp_path / "check.json").exists()


@pytest.mark.slow
def test_calibrate_data_starts_from_the_frames_calibration(tmp_path, capsys):
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip("../shared/data is not here")
    args = ["calibrate", "--data", str(split), "--ids", "000001", "000002", "--no-network", "--out", str(tmp_path)]
    assert main(args) == 0
    record = json.loads((tmp_path / "T_cam_lidar.json").read_text())
    assert record["T_cam_lidar"]["parent_frame"] == "camera_2_rectified"
    assert record["rig_calibration"]["frames"] == ["training/000001", "training/000002"]
    # The two frames' Z peaks disagree (+13 and -7 cm): the user is told how many frames would settle it.
    needed = record["rig_calibration"]["frames_needed"]
    assert set(needed) == {"tz"} and needed["tz"] > 2
    assert f"(add frames: about {needed['tz']} frames like these in all, with" in capsys.readouterr().out


def test_calibrate_names_the_frames_that_disagree_with_the_result_and_the_move(capsys):
    from kcalib.cli._rig import print_rig
    from kcalib.refine import RigCalibration

    gains = {"a": 0.004, "b": -0.001, "c": 0.002}
    result = RigCalibration(torch.eye(4), 1.1, 1.09, {"start": 1.1}, "start -> search", True, 1.0, frame_gains=gains)
    print_rig(result, 3, None)
    assert "1 of 3 frames score the search result below the start: b (" in capsys.readouterr().out
    start = torch.eye(4)
    start[:3, 3] = torch.tensor([0.01, 0.0, -0.02])
    moved = RigCalibration(torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0, T_init=start)
    print_rig(moved, 3, None)
    assert "moved from the start by 0.00 deg / 2.24 cm (tx -1.00, ty +0.00, tz +2.00 cm; rx" in capsys.readouterr().out
    print_rig(RigCalibration(torch.eye(4), 1.1, 1.09, {}, "start", False, 1.0, frame_gains={"a": -0.1}), 1, None)
    assert "below the start" not in capsys.readouterr().out  # one frame has nothing to disagree with
    # The start kept: what the search had found, and was not taken, is said (and recorded).
    refused = RigCalibration(start, 1.1, 1.1, {}, "start", False, 1.0, T_init=start, T_searched=torch.eye(4))
    print_rig(refused, 3, None)
    out = capsys.readouterr().out
    assert "kept the start; the search's result, not taken, lay 0.00 deg / 2.24 cm (tx -1.00," in out
    assert "moved from the start" not in out
    assert refused.to_dict()["search_result_from_start_cm_deg"]["tz"] == pytest.approx(2.0, abs=1e-4)
    # Its pictures show the start beside what the search proposed; a taken result is drawn as the result.
    from kcalib.cli._rig import drawn_result

    pose, label = drawn_result(refused)
    assert torch.equal(pose, torch.eye(4)) and label == "the search's result (not taken)"
    assert drawn_result(moved) == (moved.T_cam_lidar, "result")
    unmoved = RigCalibration(start, 1.1, 1.1, {}, "start", False, 1.0, T_init=start, T_searched=start.clone())
    assert drawn_result(unmoved)[1] == "result"


def test_data_frames_spread_by_max_frames(capsys):
    import argparse

    from kcalib.cli._shared import frames_of

    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip("../shared/data is not here")
    args = argparse.Namespace(
        data=str(split), ids=["000001", "000002", "000003", "000004", "000005"], max_frames=3, deskew=False
    )
    frames, camera_frame = frames_of(args)
    assert [f.name for f in frames] == ["training/000001", "training/000003", "training/000005"]
    assert camera_frame == "camera_2_rectified"
    assert "3 frames of 5 in" in capsys.readouterr().out


def test_pictures_go_to_the_frames_that_disagree_first_then_spread_evenly():
    from kcalib.cli._shared import picture_indices

    names = [f"f{i}" for i in range(10)]
    assert picture_indices(names, 8) == [0, 1, 3, 4, 5, 6, 8, 9]
    assert picture_indices(names, 3, first=["f4"]) == [0, 4, 9]
    assert picture_indices(names, 1, first=["f7", "f2"]) == [7]
    assert picture_indices(names, 0) == [] and picture_indices(names[:2], 8) == [0, 1]
    with pytest.raises(ValueError, match="--pictures must be >= 0"):
        picture_indices(names, -1)


def test_long_frame_lists_are_shortened():
    from kcalib.cli._shared import frame_names

    assert frame_names(["training/000001", "training/000002"]) == "training/000001, training/000002"
    names = [f"CAM_FRONT__{i}" for i in range(40)]
    assert (
        frame_names(names) == "CAM_FRONT__0, CAM_FRONT__1, CAM_FRONT__2, ..., CAM_FRONT__38, CAM_FRONT__39 (40 frames)"
    )


def test_the_files_written_are_said_in_one_short_line():
    from kcalib.cli._shared import say_written

    out = Path("result")
    frames = ["CAM_FRONT", "CAM_FRONT_LEFT", "CAM_BACK"]
    shared = [out / n for n in ("T_cam_lidar.json", "T_cam_lidar.yaml", "T_cam_lidar_ros.txt", "check.png")]
    extrinsics = [out / f"{f}_T_cam_lidar.{s}" for f in frames[1:] for s in ("json", "yaml")]
    drawn = [out / f"{f}_{kind}.png" for f in frames for kind in ("overlay", "edges")]
    line = say_written(shared + extrinsics + drawn, frames)
    assert line == (
        "wrote 14 files to result/: T_cam_lidar.{json,yaml}, T_cam_lidar_ros.txt, check.png; "
        "for 2 frames <frame>_T_cam_lidar.{json,yaml}; for 3 frames <frame>_overlay.png, <frame>_edges.png"
    )  # CAM_FRONT_LEFT's files are not CAM_FRONT's with a "LEFT_..." kind
    assert say_written([out / "a.json", Path("elsewhere/b.json")]) == "wrote result/a.json, elsewhere/b.json"


def test_hold_takes_translation_axes_on_calibrate_and_eval_refine(capsys):
    from kcalib.cli._parser import build_parser

    parser = build_parser()
    assert parser.parse_args(["calibrate", "--data", "d", "--hold", "tz", "tx"]).hold == ["tz", "tx"]
    assert parser.parse_args(["calibrate", "--data", "d"]).hold == ()
    assert parser.parse_args(["eval-refine", "--data", "d", "--hold", "tz", "--out", "o"]).hold == ["tz"]
    with pytest.raises(SystemExit):
        parser.parse_args(["calibrate", "--data", "d", "--hold", "rz"])
    assert "invalid choice: 'rz'" in capsys.readouterr().err
    assert main(["eval-refine", "--data", "d", "--hold", "tz", "--method", "ascent", "--out", "unused"]) == 2
    assert "--hold needs --method rig" in capsys.readouterr().err
    assert main(["calibrate", "--data", "d", "--per-frame", "--hold", "tz", "--out", "unused"]) == 2
    assert "--hold applies to the rig calibration" in capsys.readouterr().err


def test_range_split_is_an_option_of_the_rig_calibration(capsys):
    from kcalib.cli._parser import build_parser

    parser = build_parser()
    assert parser.parse_args(["calibrate", "--data", "d", "--range-split", "15"]).range_split == 15.0
    assert parser.parse_args(["eval-refine", "--data", "d", "--out", "o"]).range_split is None
    # The check's split (kcalib.refine.health_check) has the same option.
    assert parser.parse_args(["check", "--data", "d", "--range-split", "0"]).range_split == 0.0
    assert parser.parse_args(["eval-check", "--data", "d", "--range-split", "20", "--out", "o"]).range_split == 20.0
    assert main(["eval-refine", "--data", "d", "--range-split", "15", "--method", "ascent", "--out", "unused"]) == 2
    assert "--range-split needs --method rig" in capsys.readouterr().err
    assert main(["calibrate", "--data", "d", "--per-frame", "--range-split", "15", "--out", "unused"]) == 2
    assert "--range-split applies to the rig calibration" in capsys.readouterr().err
    from kcalib.cli._shared import range_split_option

    assert range_split_option(parser.parse_args(["calibrate", "--data", "d"])) == {}  # calibrate_rig's default
    assert range_split_option(parser.parse_args(["calibrate", "--data", "d", "--range-split", "0"])) == {
        "range_split_m": None
    }
    with pytest.raises(ValueError, match="--range-split must be >= 0 metres"):
        range_split_option(parser.parse_args(["calibrate", "--data", "d", "--range-split", "-1"]))


def test_restarts_are_an_option_of_the_rig_calibration(capsys):
    from kcalib.cli._parser import build_parser

    parser = build_parser()
    assert parser.parse_args(["calibrate", "--data", "d"]).restarts == 0
    assert parser.parse_args(["calibrate", "--data", "d", "--restarts", "2"]).restarts == 2
    assert parser.parse_args(["eval-refine", "--data", "d", "--restarts", "1", "--out", "o"]).restarts == 1
    assert main(["calibrate", "--data", "d", "--per-frame", "--restarts", "1", "--out", "unused"]) == 2
    assert "--restarts applies to the rig calibration" in capsys.readouterr().err
    assert main(["calibrate", "--data", "d", "--restarts", "-1", "--out", "unused"]) == 2
    assert "--restarts must be >= 0" in capsys.readouterr().err


def test_the_reach_is_an_option_of_the_rig_calibration(capsys):
    from kcalib.cli._parser import build_parser
    from kcalib.cli._shared import reach_option

    parser = build_parser()
    assert reach_option(parser.parse_args(["calibrate", "--data", "d"])) == {}  # calibrate_rig's defaults
    given = parser.parse_args(["calibrate", "--data", "d", "--reach", "3", "0.15"])
    assert reach_option(given) == {"max_rot_deg": 3.0, "max_trans_m": 0.15}
    assert parser.parse_args(["eval-refine", "--data", "d", "--reach", "4", "0.2", "--out", "o"]).reach == [4.0, 0.2]
    with pytest.raises(ValueError, match="--reach must be two positive numbers"):
        reach_option(parser.parse_args(["calibrate", "--data", "d", "--reach", "3", "0"]))
    assert main(["calibrate", "--data", "d", "--per-frame", "--reach", "3", "0.1", "--out", "unused"]) == 2
    assert "--reach applies to the rig calibration" in capsys.readouterr().err
    assert main(["eval-refine", "--data", "d", "--reach", "3", "0.1", "--method", "ascent", "--out", "unused"]) == 2
    assert "--reach needs --method rig" in capsys.readouterr().err


def test_a_result_at_the_edge_of_the_reach_is_a_warning(capsys):
    from kcalib.cli._rig import print_rig
    from kcalib.refine import RigCalibration

    edge = RigCalibration(torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0, at_reach_edge=["ty", "rx"])
    print_rig(edge, 3, None)
    assert "the edge of its reach along ty, rx" in capsys.readouterr().out
    print_rig(RigCalibration(torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0), 3, None)
    assert "reach" not in capsys.readouterr().out


def test_a_search_result_whose_rotation_the_frames_cannot_see_is_a_warning_with_advice(capsys):
    from kcalib.cli._rig import print_rig
    from kcalib.refine import RigCalibration

    winner = "start (the frames cannot see the search result's rx, rz: a false maximum)"
    refused = RigCalibration(torch.eye(4), 1.1, 1.09, {}, winner, False, 1.0, unseen_rotation=["rx", "rz"])
    print_rig(refused, 3, None)
    out = capsys.readouterr().out
    assert "warning: the frames cannot see the search result's rx, rz" in out and "the start was kept" in out
    assert "--model" in out
    print_rig(RigCalibration(torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0), 3, None)
    assert "cannot see" not in capsys.readouterr().out
    restarted = RigCalibration(
        torch.eye(4), 1.1, 1.09, {}, winner, False, 1.0, unseen_rotation=["rx"], veto_restarts=3, restart_poses=40
    )
    print_rig(restarted, 3, None)
    assert "the start was kept (and 3 restarts from a rotation grid found none)" in capsys.readouterr().out
    none_seen = RigCalibration(
        torch.eye(4), 1.1, 1.09, {}, winner, False, 1.0, unseen_rotation=["rx"], veto_restarts=0, restart_poses=40
    )
    print_rig(none_seen, 3, None)
    assert "(and none of 40 poses of a rotation grid climbed to one the frames see)" in capsys.readouterr().out
    winner = "restart 2: rotation grid 9 (worst frame) -> search"
    ranked = {"start": 1.09, "rotation grid 9 (worst frame)": 1.1}  # a restart's pose: not a first-search candidate
    found = RigCalibration(torch.eye(4), 1.1, 1.09, ranked, winner, True, 1.0, veto_restarts=2, restart_poses=40)
    print_rig(found, 3, None)
    out = capsys.readouterr().out
    assert "the first search's result was refused as a false maximum" in out and "from restart 2" in out
    assert "warning" not in out and "candidates: start only (no network)\n" in out
    assert "the best of 40 poses of a rotation grid" in out


def test_a_result_whose_rotation_the_frames_disagree_about_is_called_far_off_not_short_of_frames(capsys):
    from kcalib.cli._rig import print_rig
    from kcalib.refine import RigCalibration
    from kcalib.refine.landscape import AXES, AxisCheck, Landscape

    def axis(name, verdict):
        unit = "cm" if name.startswith("t") else "deg"
        return AxisCheck(name, unit, [0.0], [1.0], [[1.0]], 0.0, [0.0], 1.0, 0.1, 1e-3, 0.0, False, verdict)

    verdicts = {a: "not observable from these frames" if a in ("tz", "ry") else "ok" for a in AXES}
    check = Landscape(torch.eye(4), ["a", "b", "c"], 1.0, {a: axis(a, v) for a, v in verdicts.items()})
    print_rig(RigCalibration(torch.eye(4), 1.1, 1.09, {}, "network median -> search", True, 1.0, check), 3, None)
    out = capsys.readouterr().out
    assert "the frames disagree about the rotation (ry not observable)" in out
    assert "warning: the frames disagree about this extrinsic's rotation: it is probably off by a degree" in out
    assert "add frames" not in out


def test_a_move_along_an_axis_the_frames_cannot_observe_suggests_holding_it(capsys):
    from kcalib.cli._rig import print_rig
    from kcalib.refine import RigCalibration
    from kcalib.refine.landscape import AxisCheck, Landscape

    def axis(name, verdict):
        unit = "cm" if name.startswith("t") else "deg"
        return AxisCheck(name, unit, [0.0], [1.0], [[1.0]], 0.0, [0.0], 1.0, 0.1, 1e-3, 0.0, False, verdict)

    verdicts = dict.fromkeys(("tx", "ty", "rx", "ry", "rz"), "ok") | {"tz": "not observable from these frames"}
    check = Landscape(torch.eye(4), ["a", "b", "c"], 1.0, {name: axis(name, v) for name, v in verdicts.items()})
    start = torch.eye(4)
    start[2, 3] = -0.05
    moved = RigCalibration(torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0, check, T_init=start)
    print_rig(moved, 3, None)
    assert "the search moved tz +5.00 cm from the start, along what these frames cannot" in capsys.readouterr().out
    held = RigCalibration(
        torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0, check, kept_axes=["tz"], T_init=start
    )
    print_rig(held, 3, None)
    assert "--hold" not in capsys.readouterr().out  # tz was kept at the start already
    assert not held.reliable
    measured = RigCalibration(
        torch.eye(4), 1.1, 1.09, {}, "start -> search", True, 1.0, check, kept_axes=["tz"], T_init=start, held=["tz"]
    )
    print_rig(measured, 3, None)  # held as measured: the frames' blindness along tz does not make it unreliable
    assert measured.reliable and "warning" not in capsys.readouterr().out


def test_lidar_elevation_raises_every_point_of_the_data(capsys):
    import argparse

    from kcalib.cli._parser import build_parser
    from kcalib.cli._shared import frames_of
    from kcalib.geometry import raise_elevation

    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip("../shared/data is not here")
    assert build_parser().parse_args(["check", "--data", "d", "--lidar-elevation", "0.2"]).lidar_elevation == 0.2
    options = dict(data=str(split), ids=["000001"], max_frames=None, deskew=False)
    (plain,), _ = frames_of(argparse.Namespace(**options, lidar_elevation=0.0))
    (raised,), _ = frames_of(argparse.Namespace(**options, lidar_elevation=0.2))
    assert torch.equal(raised.points, raise_elevation(plain.points, 0.2))
    assert "elevation raised by +0.2 deg" in capsys.readouterr().out


@pytest.mark.slow
def test_check_scores_lidar_elevation_offsets_when_asked(tmp_path, capsys):
    keyframe = SHARED_DATA / "nuscenes_keyframe"
    if not keyframe.is_dir():
        pytest.skip("../shared/data is not here")
    args = ["check", "--data", str(keyframe), "--camera-rig", "--elevation-profile", "--pictures", "0"]
    assert main([*args, "--lidar-elevation", "0.1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "LiDAR elevation offset (deg: score gain x 1e-3 over none" in out and "+0.0: +0.00" in out
    record = json.loads((tmp_path / "check.json").read_text())
    profile = record["lidar_elevation"]
    assert len(profile["degrees"]) == len(profile["scores"]) == 13 and profile["best_deg"] in profile["degrees"]
    assert record["lidar_elevation_deg"] == 0.1  # the profile is about the points as raised by --lidar-elevation


@pytest.mark.slow
def test_a_calibration_made_with_raised_points_says_so(tmp_path):
    split = SHARED_DATA / "kitti_object" / "training"
    if not split.is_dir():
        pytest.skip("../shared/data is not here")
    args = ["calibrate", "--data", str(split), "--ids", "000001", "--no-network", "--lidar-elevation", "0.2"]
    assert main([*args, "--pictures", "0", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "T_cam_lidar.json").read_text())
    assert record["lidar_elevation_deg"] == 0.2 and "apply the same" in record["lidar_elevation_note"]


def test_a_warning_is_one_line_that_names_the_command(tmp_path, capsys, monkeypatch):
    import warnings

    import numpy as np

    from tests.data.helpers import synthetic_frames, write_folder

    frame = synthetic_frames(1)[0]
    write_folder(tmp_path / "f", frame, "npy")
    pts = frame.points.numpy().copy()
    pts[:3, :3] = np.nan  # an organised cloud's "no return"
    np.save(tmp_path / "f" / "points" / "a.npy", pts)
    (tmp_path / "f" / "calib.yaml").write_text(f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n")
    shown = warnings.showwarning
    assert main(["check", "--data", str(tmp_path / "f"), "--out", str(tmp_path / "c")]) == 0
    err = capsys.readouterr().err
    assert f"kcalib check: warning: {tmp_path / 'f' / 'points' / 'a.npy'}: dropped 3 of {len(pts)} points" in err
    assert "UserWarning" not in err and "read_scan(" not in err  # no source line behind it
    assert warnings.showwarning is shown  # restored for the caller
    np.save(tmp_path / "f" / "points" / "a.npy", frame.points.numpy()[:, :3])  # no intensity: kcalib's log warns
    monkeypatch.setattr("kcalib.inputs._SAID", set())  # it says so once a process
    assert main(["check", "--data", str(tmp_path / "f"), "--out", str(tmp_path / "c"), "--force"]) == 0
    err, out = capsys.readouterr()[::-1]
    assert "kcalib check: warning: points of frame 'a': the intensity is constant" in err
    assert "kcalib check: warning: 1 of 1 scans have no intensity (or a constant one): a; the rotation" in err
    # The surfaces' incidence judges the rotation only: no verdict on the translation.
    assert out.count("not observable from the surfaces' incidence (scans without intensity)") == 3
