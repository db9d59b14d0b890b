from dataclasses import replace

import numpy as np
import pytest
import torch

from kcalib.data import CalibrationDataset, SimulatorConfig, SyntheticFrames
from kcalib.geometry import lidar_to_pixels, transform_to_vec, vec_to_transform
from tests.conftest import edge_distance

SMALL = SimulatorConfig(image_size=(96, 320), focal=180.0, beams=32, azimuth_step_deg=0.4)


@pytest.fixture(scope="module")
def frames():
    return SyntheticFrames(3, seed=10, config=SMALL)


def test_frames_shapes_and_reproducibility(frames):
    frame = frames[0]
    assert frame.image.shape == (3, 96, 320) and frame.image.dtype == torch.float32
    assert 0.0 <= float(frame.image.min()) and float(frame.image.max()) <= 1.0
    assert frame.points.shape[1] == 4 and frame.points.shape[0] > 10_000
    assert torch.isfinite(frame.points).all() and frame.points[:, 3].min() >= 0 and frame.points[:, 3].max() <= 1
    again = SyntheticFrames(3, seed=10, config=SMALL)[0]
    assert torch.equal(frame.points, again.points) and torch.equal(frame.image, again.image)
    assert frame.name == "synthetic/10"
    with pytest.raises(IndexError):
        frames[3]


def test_rigs_vary_between_scenes(frames):
    rigs = [transform_to_vec(frames[i].T_cam_lidar) for i in range(3)]
    assert not torch.allclose(rigs[0][0], rigs[1][0]) and not torch.allclose(rigs[0][1], rigs[2][1])
    assert frames[0].K[0, 0] != frames[1].K[0, 0]
    heights = [-float(frames[i].points[:, 2].min()) for i in range(3)]
    assert all(1.5 < h < 2.0 for h in heights) and len(set(np.round(heights, 3))) == 3


def test_full_size_scan_is_hdl64_like():
    frame = SyntheticFrames(1, seed=0)[0]
    assert frame.image.shape == (3, 375, 1242)
    assert 90_000 < frame.points.shape[0] < 140_000


def test_points_project_into_the_image(frames):
    frame = frames[1]
    uv, z, valid = lidar_to_pixels(frame.points[None], frame.K[None], frame.T_cam_lidar[None])
    h, w = frame.image_size
    inside = valid & (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)
    assert int(inside.sum()) > 2000


def test_image_edges_line_up_with_depth_jumps_at_the_truth(frames):
    # Summed over frames, as for real data: a single frame's edge score is unreliable (textured tree crowns give
    # edges everywhere; scene 12 alone prefers two of these perturbations to the truth).
    truth = sum(edge_distance(frames[i], frames[i].T_cam_lidar) for i in range(3))
    g = torch.Generator().manual_seed(0)
    for _ in range(4):
        dT = vec_to_transform((torch.rand(3, generator=g) * 2 - 1) * np.radians(5.0), torch.zeros(3))
        assert sum(edge_distance(frames[i], dT @ frames[i].T_cam_lidar) for i in range(3)) > truth


def test_simulated_frames_feed_the_dataset(frames):
    sample = CalibrationDataset(frames, samples_per_epoch=2)[1]
    assert sample["depth"].shape == (1, 96, 320) and (sample["depth"] > 0).sum() > 500


def test_write_kitti_object_roundtrip(frames, tmp_path):
    from kcalib.data import KittiObjectFrames, write_kitti_object

    ids = write_kitti_object([frames[0], frames[1]], tmp_path / "split")
    assert ids == ["000000", "000001"]
    back = KittiObjectFrames(tmp_path / "split")
    assert len(back) == 2
    for original, loaded in zip([frames[0], frames[1]], back, strict=True):
        assert torch.equal(loaded.points, original.points)
        assert torch.allclose(loaded.K, original.K) and torch.allclose(
            loaded.T_cam_lidar, original.T_cam_lidar, atol=1e-6
        )
        assert (loaded.image - original.image).abs().max() <= 0.5 / 255 + 1e-6
    with pytest.raises(FileExistsError, match="000000.png exists"):
        write_kitti_object([frames[0]], tmp_path / "split")
    write_kitti_object([frames[2]], tmp_path / "split", overwrite=True)
    assert torch.equal(KittiObjectFrames(tmp_path / "split")[0].points, frames[2].points)


def _pixel_rays(K, size):
    """``(H * W, 3)`` rays of a pinhole camera's pixel centres on the z = 1 plane, row by row, float64."""
    h, w = size
    rows, cols = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    K = K.double()
    return torch.stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], torch.ones_like(cols)], -1).reshape(
        -1, 3
    )


def test_culling_gives_the_same_hits_as_testing_every_ray():
    from kcalib.data.synthetic import _camera_candidates, _lidar_candidates, _Scene
    from kcalib.geometry import invert_transform

    frame = SyntheticFrames(1, seed=3, config=SMALL)[0]
    scene = _Scene(np.random.default_rng(3), 1.73, torch.device("cpu"))
    h, w = SMALL.image_size
    rays = _pixel_rays(frame.K, (h, w))
    T_lidar_cam = invert_transform(frame.T_cam_lidar.double())
    dirs = rays @ T_lidar_cam[:3, :3].T
    dirs = (dirs / dirs.norm(dim=1, keepdim=True)).float()
    origin = T_lidar_cam[:3, 3].float()
    culled = scene.cast(
        origin, dirs, _camera_candidates(scene.bounds(), frame.T_cam_lidar.double(), rays[:, :2], (h, w), "cpu")
    )
    full = scene.cast(origin, dirs)
    assert torch.equal(culled[1], full[1]) and torch.allclose(culled[0], full[0])
    assert (full[1] >= 0).sum() > 1000  # the camera sees primitives, not only ground and sky
    azimuth = torch.deg2rad(torch.arange(-180.0, 180.0, SMALL.azimuth_step_deg, dtype=torch.float64))
    elevation = torch.deg2rad(torch.linspace(*SMALL.elevation_deg, SMALL.beams, dtype=torch.float64))
    el, az = torch.meshgrid(elevation, azimuth, indexing="ij")
    beams = torch.stack([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()], -1).reshape(-1, 3).float()
    culled = scene.cast(torch.zeros(3), beams, _lidar_candidates(scene.bounds(), azimuth, elevation, "cpu"))
    full = scene.cast(torch.zeros(3), beams)
    assert torch.equal(culled[1], full[1]) and torch.allclose(culled[0], full[0])
    assert (full[1] >= 0).sum() > 1000


def test_camera_culling_per_row_and_column_picks_the_pixels_the_per_pixel_test_picks():
    from kcalib.data.synthetic import _camera_candidates, _pixel_grid, _Scene

    frame = SyntheticFrames(1, seed=5, config=SMALL)[0]
    scene = _Scene(np.random.default_rng(5), 1.73, torch.device("cpu"))
    h, w = SMALL.image_size
    xy = _pixel_rays(frame.K, (h, w))[:, :2]
    assert _pixel_grid(xy, (h, w)) is not None
    bent = xy.clone()
    bent[:, 0] += 1e-3 * bent[:, 1] ** 2  # a lens: a column's rays no longer share one x
    assert _pixel_grid(bent, (h, w)) is None
    separable = _camera_candidates(scene.bounds(), frame.T_cam_lidar.double(), xy, (h, w), "cpu")
    # The per-pixel test, as for a lens: the same pixels in the same order.
    per_pixel = _camera_candidates(scene.bounds(), frame.T_cam_lidar.double(), xy, (1, h * w), "cpu")
    assert sum(c is not None and len(c) > 0 for c in separable) > 10
    for a, b in zip(separable, per_pixel, strict=True):
        assert (a is None and b is None) or torch.equal(a, b)


def test_a_distorted_camera_is_rendered_through_its_lens():
    from kcalib.data import Frame
    from kcalib.refine import RigObjective

    lens = replace(
        SMALL, distortion=(-0.3, 0.1, 0.0005, -0.0003, -0.02), image_size=(150, 240), focal=125.0, mount_rot_deg=0.0
    )
    frame = SyntheticFrames(1, seed=4, config=lens)[0]
    assert frame.camera.is_distorted and frame.camera.model == "radtan"
    plain = SyntheticFrames(1, seed=4, config=replace(lens, distortion=None))[0]
    assert torch.equal(plain.points, frame.points) and not torch.equal(plain.image, frame.image)
    # Image and scan agree through the lens, and less so through the pinhole K alone.
    pinhole = Frame(frame.image, frame.points, frame.K, frame.T_cam_lidar)
    with_lens = float(RigObjective([frame], frame.T_cam_lidar).scores(frame.T_cam_lidar, 1.0)[0])
    without = float(RigObjective([pinhole], frame.T_cam_lidar).scores(frame.T_cam_lidar, 1.0)[0])
    assert with_lens > without + 0.01
