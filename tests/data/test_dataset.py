import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from kcalib.data import (
    CalibrationDataset,
    collate_calibration,
    load_perturbations,
    save_perturbations,
)
from kcalib.geometry import transform_to_vec
from tests.data.helpers import synthetic_frames


def test_dataset_sample_contents():
    frames = synthetic_frames(3)
    ds = CalibrationDataset(frames, max_rot_deg=10.0, max_trans_m=0.25, samples_per_epoch=6)
    assert len(ds) == 6
    s = ds[4]
    assert s["name"] == "synthetic/1" and s["image"].shape == (3, 60, 200)
    assert s["depth"].shape == s["depth_dense"].shape == (1, 60, 200)
    assert (s["depth_dense"] > 0).sum() > (s["depth"] > 0).sum() > 50
    assert torch.allclose(s["T_init"], s["T_rand"] @ s["T_cam_lidar"])
    assert torch.allclose(s["T_target"] @ s["T_init"], s["T_cam_lidar"], atol=1e-5)
    r, t = transform_to_vec(s["T_rand"])
    assert r.abs().max() <= np.radians(10.0) + 1e-6 and t.abs().max() <= 0.25


def test_dataset_training_draws_are_reproducible_and_change_per_epoch():
    ds = CalibrationDataset(synthetic_frames(2), samples_per_epoch=4, seed=7)
    first = ds[1]["T_rand"]
    assert torch.equal(first, ds[1]["T_rand"])
    assert not torch.equal(first, ds[2]["T_rand"])
    ds.set_epoch(1)
    assert not torch.equal(first, ds[1]["T_rand"])
    ds.set_epoch(0)
    assert torch.equal(first, ds[1]["T_rand"])


def test_fixed_split_csv_roundtrip(tmp_path):
    frames = synthetic_frames(3)
    ds = CalibrationDataset(frames)
    frame_index, T_rand = ds.fixed_perturbations(10, seed=3)
    path = tmp_path / "test.csv"
    save_perturbations(path, frame_index, T_rand)
    with pytest.raises(FileExistsError, match="test.csv exists"):
        save_perturbations(path, frame_index, T_rand)
    index2, T2 = load_perturbations(path)
    assert torch.equal(index2, frame_index) and torch.allclose(T2, T_rand, atol=1e-12)
    test = CalibrationDataset(frames, perturbations=path)
    assert len(test) == 10
    assert torch.allclose(test[7]["T_rand"].double(), T_rand[7], atol=1e-6) and test[7]["name"] == "synthetic/1"
    test.set_epoch(5)
    assert torch.allclose(test[7]["T_rand"].double(), T_rand[7], atol=1e-6)
    path.write_text("sample,frame,rx_rad,ry_rad,rz_rad,tx_m,ty_m,tz_m\n0,0,0.1,0.2,x,0,0,0\n")
    with pytest.raises(ValueError, match="test.csv:2: malformed row"):
        load_perturbations(path)
    with pytest.raises(ValueError, match="refer to frame 9"):
        CalibrationDataset(frames[:2], perturbations=(torch.tensor([9]), T_rand[:1]))


def test_collate_pads_points_and_works_with_workers():
    ds = CalibrationDataset(synthetic_frames(3), samples_per_epoch=6)
    loader = DataLoader(ds, batch_size=3, num_workers=2, collate_fn=collate_calibration)
    batches = list(loader)
    assert len(batches) == 2
    b = batches[0]
    assert b["points"].shape == (3, 2200, 4) and b["lengths"].tolist() == [2000, 2100, 2200]
    assert (b["points"][0, 2000:] == 0).all()
    assert b["image"].shape == (3, 3, 60, 200) and b["T_target"].shape == (3, 4, 4) and len(b["name"]) == 3
    assert torch.equal(b["T_rand"][1], ds[1]["T_rand"])  # workers draw what the main process draws


def test_collate_rejects_mixed_sizes():
    frames = synthetic_frames(1) + synthetic_frames(1, size=(50, 100))
    ds = CalibrationDataset(frames)
    with pytest.raises(ValueError, match="share a size"):
        collate_calibration([ds[0], ds[1]])
    assert collate_calibration([CalibrationDataset(frames, image_size=(60, 200))[1]])["image"].shape == (1, 3, 60, 200)
