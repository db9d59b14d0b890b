import json
import shutil

import numpy as np
import pytest
import torch
from skimage import io
from torch.utils.data import DataLoader

from kcalib.data import (
    CalibrationDataset,
    FolderFrames,
    Frame,
    KittiRawFrames,
    collate_calibration,
    load_perturbations,
    pad_frame,
    read_intrinsics_and_extrinsic,
    read_pcd,
    read_scan,
    resize_frame,
    save_perturbations,
)
from kcalib.geometry import lidar_to_pixels, transform_to_vec
from tests.conftest import kitti_K, kitti_T, require_shared_data, scan_points


def synthetic_frames(n=3, size=(60, 200)):
    K = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])
    frames = []
    for i in range(n):
        g = torch.Generator().manual_seed(i)
        pts = torch.cat([scan_points(2000 + 100 * i, 1, g)[0], torch.rand(2000 + 100 * i, 1, generator=g)], 1)
        frames.append(Frame(torch.rand(3, *size, generator=g), pts, K, kitti_T(), name=f"synthetic/{i}"))
    return frames


def write_folder(root, frame, fmt):
    (root / "images").mkdir(parents=True)
    (root / "points").mkdir()
    io.imsave(
        root / "images" / "a.png", (frame.image.permute(1, 2, 0).numpy() * 255).astype(np.uint8), check_contrast=False
    )
    pts = frame.points.numpy()
    if fmt == "npy":
        np.save(root / "points" / "a.npy", pts)
    elif fmt == "bin":
        pts.tofile(root / "points" / "a.bin")
    else:
        header = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        header += f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA {fmt}\n"
        body = (
            pts.astype(np.float32).tobytes()
            if fmt == "binary"
            else "\n".join(" ".join(f"{v:.9g}" for v in p) for p in pts)
        )
        (root / "points" / "a.pcd").write_bytes(header.encode() + (body if isinstance(body, bytes) else body.encode()))


@pytest.mark.parametrize("fmt", ["npy", "bin", "ascii", "binary"])
def test_folder_frames_formats(tmp_path, fmt):
    frame = synthetic_frames(1)[0]
    write_folder(tmp_path, frame, fmt)
    (tmp_path / "calib.yaml").write_text(f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n")
    loaded = FolderFrames(tmp_path)
    assert len(loaded) == 1
    out = loaded[0]
    assert torch.allclose(out.points, frame.points, atol=1e-6)
    assert torch.allclose(out.K, frame.K) and torch.allclose(out.T_cam_lidar, frame.T_cam_lidar)
    assert out.image.shape == frame.image.shape and (out.image - frame.image).abs().max() < 1 / 255 + 1e-6


def test_calibration_json_and_inverse(tmp_path):
    T = kitti_T()
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"K": kitti_K().flatten().tolist(), "T_lidar_cam": torch.linalg.inv(T).tolist()}))
    K, T_read = read_intrinsics_and_extrinsic(path)
    assert torch.allclose(K, kitti_K()) and torch.allclose(T_read, T, atol=1e-6)
    path.write_text('{"K": [1, 2]}')
    with pytest.raises(ValueError, match="c.json: 'K' must hold 9 numbers"):
        read_intrinsics_and_extrinsic(path)
    path.write_text('{"K": [[1,0,0],[0,1,0],[0,0,1]]}')
    with pytest.raises(ValueError, match="missing T_cam_lidar"):
        read_intrinsics_and_extrinsic(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_intrinsics_and_extrinsic(path)


def test_folder_unpaired_and_bad_scans(tmp_path):
    frame = synthetic_frames(1)[0]
    write_folder(tmp_path, frame, "npy")
    (tmp_path / "calib.yaml").write_text(f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n")
    np.save(tmp_path / "points" / "b.npy", np.zeros((5, 3), np.float32))
    with pytest.raises(ValueError, match=r"1 files have no partner.*'b'"):
        FolderFrames(tmp_path)
    np.save(tmp_path / "points" / "b.npy", np.zeros((5, 2), np.float32))
    with pytest.raises(ValueError, match=r"b.npy: expected an \(N, 3\) or \(N, 4\)"):
        read_scan(tmp_path / "points" / "b.npy")
    pcd = tmp_path / "c.pcd"
    pcd.write_text(
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
        "1 2 3\nnan nan nan\n"
    )
    with pytest.warns(UserWarning, match="dropped 1 of 2 points"):
        assert read_pcd(pcd).shape == (1, 4)
    pcd.write_text("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2\nDATA binary_compressed\n")
    with pytest.raises(ValueError, match="binary_compressed"):
        read_pcd(pcd)
    with pytest.raises(FileNotFoundError, match="no calib.yaml"):
        FolderFrames(tmp_path / "points")


def test_raw_layout_loader(tmp_path):
    shared = require_shared_data()
    date = tmp_path / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    (drive / "image_02" / "data").mkdir(parents=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        shutil.copy(shared / "kitti_raw_calib" / "2011_09_26" / name, date / name)
    obj = shared / "kitti_object" / "training"
    shutil.copy(obj / "velodyne" / "000001.bin", drive / "velodyne_points" / "data" / "0000000000.bin")
    shutil.copy(obj / "image_2" / "000001.png", drive / "image_02" / "data" / "0000000000.png")
    frames = KittiRawFrames(date, drive.name)
    assert len(frames) == 1 and frames[0].image.shape == (3, 375, 1242)
    shutil.copy(obj / "image_2" / "000000.png", drive / "image_02" / "data" / "0000000000.png")
    with pytest.raises(ValueError, match=r"image is \(370, 1224\) but S_rect_02 says \(375, 1242\)"):
        frames[0]


def test_resize_keeps_projection_consistent():
    frame = synthetic_frames(1, size=(60, 200))[0]
    small = resize_frame(frame, (30, 100))
    uv, _, valid = lidar_to_pixels(frame.points[None], frame.K[None], frame.T_cam_lidar[None])
    uv2, _, _ = lidar_to_pixels(small.points[None], small.K[None], small.T_cam_lidar[None])
    assert torch.allclose(uv2[valid], (uv[valid] + 0.5) * 0.5 - 0.5, atol=1e-3)
    padded = pad_frame(frame, (64, 210))
    assert padded.image.shape == (3, 64, 210) and torch.equal(padded.K, frame.K)
    with pytest.raises(ValueError, match="smaller than the image"):
        pad_frame(frame, (50, 210))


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


def test_open_frames_picks_the_layout(tmp_path):
    from kcalib.data import KittiObjectFrames, open_frames

    frame = synthetic_frames(1)[0]
    write_folder(tmp_path / "folder", frame, "npy")
    (tmp_path / "folder" / "calib.yaml").write_text(
        f"K: {frame.K.tolist()}\nT_cam_lidar: {frame.T_cam_lidar.tolist()}\n"
    )
    assert isinstance(open_frames(tmp_path / "folder"), FolderFrames)
    with pytest.raises(ValueError, match="not a KITTI split"):
        open_frames(tmp_path / "folder", ids=["a"])
    with pytest.raises(FileNotFoundError, match="data folder not found"):
        open_frames(tmp_path / "none")
    kitti = require_shared_data() / "kitti_object" / "training"
    assert isinstance(open_frames(kitti, ids=["000001"]), KittiObjectFrames)


def _write_compressed_pcd(path, columns):
    """Write a PCD the way PCL does by default: DATA binary_compressed, LZF over the fields one after another."""
    import lzf

    names = list(columns)
    types = {np.dtype(np.float32): ("F", 4), np.dtype(np.uint16): ("U", 2), np.dtype(np.float64): ("F", 8)}
    n = len(columns[names[0]])
    header = "\n".join(["VERSION 0.7", "FIELDS " + " ".join(names),
                        "SIZE " + " ".join(str(types[columns[k].dtype][1]) for k in names),
                        "TYPE " + " ".join(types[columns[k].dtype][0] for k in names),
                        "COUNT " + " ".join("1" for _ in names), f"WIDTH {n}", "HEIGHT 1",
                        "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", "DATA binary_compressed"]) + "\n"  # fmt: skip
    body = b"".join(np.ascontiguousarray(columns[k]).tobytes() for k in names)
    packed = lzf.compress(body, 2 * len(body) + 16)  # random floats do not shrink: allow growth
    path.write_bytes(header.encode() + np.array([len(packed), len(body)], "<u4").tobytes() + packed)


def test_pcd_binary_compressed_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(500, 3)).astype(np.float32) * 10
    columns = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "ring": rng.integers(0, 64, 500).astype(np.uint16),
               "intensity": rng.uniform(0, 255, 500).astype(np.float32)}  # fmt: skip
    _write_compressed_pcd(tmp_path / "scan.pcd", columns)
    pts = read_scan(tmp_path / "scan.pcd")
    assert pts.shape == (500, 4)
    assert torch.equal(pts[:, :3], torch.from_numpy(xyz)) and torch.equal(
        pts[:, 3], torch.from_numpy(columns["intensity"])
    )
    raw = (tmp_path / "scan.pcd").read_bytes()
    (tmp_path / "cut.pcd").write_bytes(raw[: len(raw) - 50])
    with pytest.raises(ValueError, match="cut.pcd: binary_compressed PCD body holds"):
        read_scan(tmp_path / "cut.pcd")


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_scans_by_property_name(tmp_path, fmt):
    rng = np.random.default_rng(1)
    n = 200
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    reflectivity = rng.integers(0, 255, n).astype(np.uint8)
    header = "\n".join(["ply", f"format {fmt} 1.0", f"element vertex {n}", "property float x", "property float y",
                        "property float z", "property uchar reflectivity", "property ushort ring",
                        "element face 0", "property list uchar int vertex_indices", "end_header"]) + "\n"  # fmt: skip
    ring = np.arange(n, dtype=np.uint16)
    if fmt == "ascii":
        body = "".join(
            f"{a} {b} {c} {r} {g}\n" for (a, b, c), r, g in zip(xyz.tolist(), reflectivity, ring, strict=True)
        )
        data = header.encode() + body.encode()
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        rows = np.zeros(n, dtype=[("x", order + "f4"), ("y", order + "f4"), ("z", order + "f4"), ("r", "u1"),
                                  ("g", order + "u2")])  # fmt: skip
        rows["x"], rows["y"], rows["z"], rows["r"], rows["g"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], reflectivity, ring
        data = header.encode() + rows.tobytes()
    (tmp_path / "scan.ply").write_bytes(data)
    pts = read_scan(tmp_path / "scan.ply")
    assert torch.allclose(pts[:, :3], torch.from_numpy(xyz), atol=1e-6)
    assert torch.equal(pts[:, 3], torch.from_numpy(reflectivity.astype(np.float32)))
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(ValueError, match="bad.ply: PLY vertices need x, y, z"):
        read_scan(tmp_path / "bad.ply")
