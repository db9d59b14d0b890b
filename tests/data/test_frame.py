import numpy as np
import pytest
import torch

from kcalib.data import Frame
from kcalib.data.frame import kitti_cam2_extrinsic

K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])


def test_frame_takes_user_arrays_and_names_itself_in_errors():
    image = np.full((64, 128, 3), 128, dtype=np.uint8)  # what PIL or OpenCV give
    points = np.random.default_rng(0).uniform(0, 255, (500, 4)).astype(np.float32)
    points[:, :3] /= 5.0  # metres, the intensity in 0-255
    frame = Frame(image, points, K, torch.eye(4), "cam0/000001", distortion=torch.tensor([-0.1, 0.01, 0.0, 0.0]))
    assert frame.image.shape == (3, 64, 128) and frame.image_size == (64, 128)
    assert frame.intensity_unit == "0-255" and float(frame.points[:, 3].max()) <= 1.0
    assert frame.camera.image_size == (64, 128) and frame.camera.model == "radtan"
    with pytest.raises(ValueError, match="T_cam_lidar of frame 'cam0/000001'"):
        Frame(image, points, K, torch.eye(3), "cam0/000001")
    with pytest.raises(ValueError, match="points of frame 'x'"):
        Frame(image, np.full((10, 4), np.nan, dtype=np.float32), K, torch.eye(4), "x")


def test_kitti_cam2_extrinsic_reproduces_kittis_projection():
    rng = np.random.default_rng(1)
    P2 = np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]])
    angle = 0.01
    R0 = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    Tr = np.concatenate([np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]]), rng.normal(0, 0.1, (3, 1))], 1)
    K, T = kitti_cam2_extrinsic(P2, R0, Tr)
    x = np.concatenate([rng.uniform(5, 30, (20, 3)), np.ones((20, 1))], 1)
    R0_h = np.eye(4)
    R0_h[:3, :3] = R0
    Tr_h = np.concatenate([Tr, [[0, 0, 0, 1]]])
    np.testing.assert_allclose(K @ (T @ x.T)[:3], P2 @ R0_h @ Tr_h @ x.T, rtol=1e-10, atol=1e-8)


def test_repeated_scenes_names_the_frames_that_show_an_earlier_frames_image():
    from kcalib.data import repeated_scenes

    K = torch.tensor([[50.0, 0.0, 63.5], [0.0, 50.0, 31.5], [0.0, 0.0, 1.0]])
    pts = torch.rand(200, 4, generator=torch.Generator().manual_seed(0)) + torch.tensor([0.0, 0.0, 5.0, 0.0])
    g = torch.Generator().manual_seed(1)
    scene = torch.rand(3, 64, 128, generator=g)
    noisy = (scene + 0.01 * torch.randn(scene.shape, generator=g)).clamp(0, 1)  # the rig stood still
    moved = torch.roll(scene, 12, dims=2)  # the rig moved on
    other_size = torch.rand(3, 32, 64, generator=g)
    with pytest.warns(UserWarning, match="principal point"):  # K is the 64 x 128 image's
        frames = [Frame(image, pts, K, torch.eye(4)) for image in (scene, moved, noisy, other_size, scene)]
    assert repeated_scenes(frames) == [2, 4]  # not the moved scene (1) nor the other image size (3)
    assert repeated_scenes(frames, tolerance=0.0) == [4]
    assert repeated_scenes(frames[:2]) == []
    around = torch.stack([torch.eye(4)] * 4 + [torch.diag(torch.tensor([-1.0, 1.0, -1.0, 1.0]))])
    assert repeated_scenes(frames, mounts=around) == [2]  # frame 4 is another camera of the rig


def test_a_principal_point_far_from_the_centre_warns_once_for_frames_that_share_k():
    import warnings

    from kcalib.data.frame import warn_off_centre_principal_point

    K = torch.tensor([[721.5, 0.0, 609.6], [0.0, 721.5, 172.9], [0.0, 0.0, 1.0]])  # KITTI's camera 2, 1242 x 375
    pts = torch.rand(200, 4, generator=torch.Generator().manual_seed(0)) + torch.tensor([0.0, 0.0, 5.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Frame(torch.rand(3, 375, 1242), pts, K, torch.eye(4))  # its own size: silent
        assert not warn_off_centre_principal_point(K, (375, 1242))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")  # Python's own: a message once per place
        for name in ("a", "b", "c"):
            Frame(torch.rand(3, 188, 621), pts, K, torch.eye(4), name=name)  # resized by half, K not
    assert len(caught) == 1  # one message for the frames that share K, not one per frame
    assert "(609.6, 172.9) lies far from the centre of the 621 x 188 image" in str(caught[0].message)
    assert caught[0].filename == __file__  # it points at the caller's line, not at kcalib
    with pytest.warns(UserWarning, match="1242 x 187 image"):
        assert warn_off_centre_principal_point(K, (375 // 2, 1242))  # cropped to the top half


def test_a_scan_in_millimetres_warns_once():
    import warnings

    from kcalib.data.frame import warn_if_not_metres

    K = torch.tensor([[50.0, 0.0, 31.5], [0.0, 50.0, 15.5], [0.0, 0.0, 1.0]])
    metres = torch.rand(500, 4, generator=torch.Generator().manual_seed(0)) * torch.tensor([40.0, 20.0, 3.0, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Frame(torch.rand(3, 32, 64), metres, K, torch.eye(4))  # metres: silent
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        for _ in range(3):
            Frame(torch.rand(3, 32, 64), metres * torch.tensor([1000.0, 1000.0, 1000.0, 1.0]), K, torch.eye(4))
    assert len(caught) == 1 and "are they in millimetres?" in str(caught[0].message)
    with pytest.warns(UserWarning, match="are they in centimetres"):
        assert warn_if_not_metres(metres * 100)
