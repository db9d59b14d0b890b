import pytest
import torch

from kcalib.data import Frame
from kcalib.geometry import vec_to_transform
from kcalib.refine import RigObjective, reflectance_bins
from tests.refine.conftest import rotated


def test_reflectance_bins_do_not_depend_on_the_intensity_scale():
    intensity = torch.rand(1000, generator=torch.Generator().manual_seed(0))
    intensity[:200] = 0.0  # ties, as KITTI's many zero returns
    bins = reflectance_bins(intensity, 16)
    for scale in (255.0, 65535.0):
        assert torch.equal(reflectance_bins(intensity * scale, 16), bins)
    assert bins.min() == 0 and bins.max() == 15 and len(set(bins[:200].tolist())) == 1
    with pytest.raises(ValueError, match="points of frame 'a': the intensity channel is constant.*no substitute"):
        reflectance_bins(torch.full((10,), 3.0), 16, "points of frame 'a'")


def test_points_without_intensity_are_a_clear_error(frame):
    bare = Frame(frame.image, frame.points[:, :3], frame.K, frame.T_cam_lidar, "bare")
    with pytest.raises(ValueError, match="points of frame 'bare' have no intensity column"):
        RigObjective([bare], frame.T_cam_lidar)


def test_scores_shapes_range_and_peak_at_the_truth(frame):
    objective = RigObjective([frame, frame], frame.T_cam_lidar)
    poses = torch.stack([frame.T_cam_lidar] + [rotated(frame.T_cam_lidar, a, d) for a in range(3) for d in (-1, 1)])
    scores = objective.scores(poses, blur_px=1.0)
    assert scores.shape == (7, 2) and objective.scores(frame.T_cam_lidar).shape == (2,)
    assert ((scores >= 1.0) & (scores <= 2.0)).all()
    assert (scores[1:, 0] < scores[0, 0]).all()


def test_scores_are_differentiable_wrt_the_pose(frame):
    objective = RigObjective([frame], frame.T_cam_lidar)
    r = torch.zeros(3, requires_grad=True)
    value = objective.scores(vec_to_transform(r, torch.zeros(3)) @ rotated(frame.T_cam_lidar, 0, 0.5), 2.0)
    value.sum().backward()
    assert torch.isfinite(r.grad).all() and r.grad.abs().sum() > 0


def test_poses_scored_in_chunks_score_as_in_one_batch(frame, monkeypatch):
    import kcalib.refine.rig_objective as rig_objective
    from kcalib.refine.landscape import perturb

    xi = torch.randn(7, 6, generator=torch.Generator().manual_seed(0)) * torch.tensor([0.05] * 3 + [0.02] * 3)
    poses = perturb(frame.T_cam_lidar, xi).requires_grad_(True)
    objective = RigObjective([frame, frame], frame.T_cam_lidar)
    outputs = []
    for budget in (10**12, 2 * len(objective.points[0])):  # one batch; then two or three poses at a time
        monkeypatch.setattr(rig_objective, "POSE_POINT_BUDGET", budget)
        poses.grad = None
        values = [objective.scores(poses, 2.0), objective.scores(poses, 1.0, folds=4)]
        values[0].sum().backward()
        outputs.append(values + [poses.grad.clone()])
    # Equal up to float rounding: batched products and gradient sums run in another order.
    for whole, chunked in zip(outputs[0][:2], outputs[1][:2], strict=True):
        assert torch.allclose(whole, chunked, rtol=0, atol=1e-6)
    assert torch.allclose(outputs[0][2], outputs[1][2], rtol=1e-3, atol=1e-5)
    assert objective.scores(torch.empty(0, 4, 4)).shape == (0, 2)


def test_occlusion_test_drops_the_hidden_point():
    K = torch.tensor([[100.0, 0.0, 31.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
    wall = torch.stack(torch.meshgrid(torch.linspace(-1, 1, 30), torch.linspace(-1, 1, 30), indexing="ij"), -1)
    near = torch.cat([wall.reshape(-1, 2), torch.full((900, 1), 5.0)], 1)
    hidden = torch.tensor([[0.0, 0.0, 9.0]])  # straight behind the wall
    pts = torch.cat([near, hidden])
    pts = torch.cat([pts, torch.rand(len(pts), 1, generator=torch.Generator().manual_seed(0))], 1)
    f = Frame(torch.rand(3, 64, 64), pts, K, torch.eye(4))
    assert not RigObjective([f], torch.eye(4)).visible[0][-1]
    assert RigObjective([f], torch.eye(4), occlusion_window=0).visible[0][-1]
    assert RigObjective([f], torch.eye(4)).visible[0][:-1].float().mean() > 0.95


def test_several_references_judge_each_pose_with_its_own_occlusion(frame):
    from kcalib.refine.landscape import perturb

    xi = torch.tensor([[0.0] * 6, [0.2, -0.1, 0.25, 0.02, -0.03, 0.01], [-0.2, 0.1, -0.1, -0.04, 0.02, 0.0]])
    poses = perturb(frame.T_cam_lidar, xi)
    objective = RigObjective([frame, frame], frame.T_cam_lidar)
    alone, hidden = [], []
    for pose in poses:
        objective.set_reference(pose)
        alone.append(objective.scores(pose, 2.0))
        hidden.append(int((~objective.visible[0]).sum()))
    alone = torch.stack(alone)
    objective.set_reference(poses[0])
    # The references see different points: scored from one of them, the other poses score differently.
    assert float((objective.scores(poses, 2.0) - alone).abs().max()) > 1e-4
    objective.set_reference(poses)
    assert torch.allclose(objective.scores(poses, 2.0), alone, atol=1e-6)
    # The kept points are the union of the references' visible points: fewer are hidden than from any one.
    assert 0 < int((~objective.visible[0]).sum()) < min(hidden)
    with pytest.raises(ValueError, match=r"one pose per reference \(3\)"):
        objective.scores(poses[:2])
    with pytest.raises(ValueError, match="column partition needs one reference"):
        objective.scores(poses, folds=2, partition="columns")


def test_column_folds_split_the_points_by_where_they_land_in_the_image():
    K = torch.tensor([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(4000, 4, generator=g) * torch.tensor([4.0, 2.0, 0.0, 1.0]) + torch.tensor([-2.0, -1.0, 6.0, 0.0])
    stripes = lambda x: (torch.sin(3.0 * x) > 0).float()  # noqa: E731
    pts[:, 3] = stripes(pts[:, 0])  # a wall painted in stripes; the left half of the image shows them
    columns = torch.arange(128.0)
    gray = torch.where(columns < 64, stripes((columns - 63.5) * 6.0 / 100.0), torch.full_like(columns, 0.5))
    image = gray.expand(3, 64, 128).clone()
    objective = RigObjective([Frame(image, pts, K, torch.eye(4))], torch.eye(4), occlusion_window=0)
    left = objective._column_positions()[0] < 0.5
    assert 0.4 < float(left.float().mean()) < 0.6
    halves = objective.scores(torch.eye(4), 0.0, folds=2, partition="columns")
    interleaved = objective.scores(torch.eye(4), 0.0, folds=2)
    assert halves.shape == interleaved.shape == (2,)
    # Each half is the NMI of its own points alone: the textured left half scores far above the flat right half,
    # where interleaved folds both sample the whole image alike.
    assert float(halves[0] - halves[1]) > 0.1 and abs(float(interleaved[0] - interleaved[1])) < 0.05
    with pytest.raises(ValueError, match="partition"):
        objective.scores(torch.eye(4), 0.0, folds=2, partition="rows")


def test_few_points_in_the_image_do_not_score_as_aligned(frame):
    objective = RigObjective([frame], frame.T_cam_lidar)
    truth = float(objective.scores(frame.T_cam_lidar, 2.0))
    for degrees in (15.0, -15.0):  # most points leave the image: small-sample histograms would look aligned
        assert float(objective.scores(rotated(frame.T_cam_lidar, 0, degrees), 2.0)) < truth


def test_rig_objective_argument_errors(frame):
    with pytest.raises(ValueError, match="frames is empty"):
        RigObjective([], torch.eye(4))
    with pytest.raises(ValueError, match="T_ref"):
        RigObjective([frame], torch.eye(3))
    with pytest.raises(ValueError, match="occlusion_window"):
        RigObjective([frame], frame.T_cam_lidar, occlusion_window=4)
    with pytest.raises(ValueError, match="reach_m"):
        RigObjective([frame], frame.T_cam_lidar, reach_m=-0.1)
    no_intensity = Frame(frame.image, frame.points[:, :3], frame.K, frame.T_cam_lidar, name="xyz")
    with pytest.raises(ValueError, match="'xyz'.*intensity"):
        RigObjective([no_intensity], frame.T_cam_lidar)
    with pytest.raises(ValueError, match="T_cam_lidar must have shape"):
        RigObjective([frame], frame.T_cam_lidar).scores(torch.eye(4)[None, :3])


def test_mounts_score_each_camera_of_a_rig_at_its_own_extrinsic():
    from kcalib.data import SimulatorConfig, SyntheticFrames
    from kcalib.refine import camera_rig
    from kcalib.refine.landscape import perturb

    config = SimulatorConfig(image_size=(96, 320), focal=185.0, beams=32, azimuth_step_deg=0.4)
    scenes = SyntheticFrames(2, seed=7, config=config)
    frames = [scenes[0], scenes[1]]  # two different extrinsics: two cameras of one rig
    assert not torch.allclose(frames[0].T_cam_lidar, frames[1].T_cam_lidar)
    mounts, T_ref = camera_rig(frames)
    assert torch.allclose(mounts[0], torch.eye(4), atol=1e-6) and torch.allclose(T_ref, frames[0].T_cam_lidar)
    xi = torch.tensor([[0.0] * 6, [0.05, -0.02, 0.1, 0.01, -0.02, 0.005]])
    poses = perturb(T_ref, xi)  # corrections of the reference camera
    rig = RigObjective(frames, T_ref, mounts=mounts).scores(poses)
    for i, frame in enumerate(frames):  # each camera alone, at the extrinsic the mount gives it
        alone = RigObjective([frame], mounts[i] @ T_ref).scores(mounts[i] @ poses)
        assert torch.allclose(rig[:, i], alone[:, 0], atol=1e-5), (i, rig, alone)
    assert float(rig[0].mean()) > float(rig[1].mean())  # the truth beats the moved pose on the rig
    with pytest.raises(ValueError, match=r"mounts must have shape \(2, 4, 4\)"):
        RigObjective(frames, T_ref, mounts=mounts[:1])


def test_a_range_split_scores_the_mean_of_the_near_and_far_points_nmi(frame):
    rng = frame.points[:, :3].norm(dim=1)
    split_m = float(rng.median())
    near = Frame(frame.image, frame.points[rng < split_m], frame.K, frame.T_cam_lidar)
    far = Frame(frame.image, frame.points[rng >= split_m], frame.K, frame.T_cam_lidar)
    poses = torch.stack([frame.T_cam_lidar] + [rotated(frame.T_cam_lidar, a, 0.3) for a in range(3)])
    # Without the occlusion test each part's histogram is that of its points alone.
    split = RigObjective([frame], frame.T_cam_lidar, occlusion_window=0, range_split_m=split_m)
    parts = [RigObjective([f], frame.T_cam_lidar, occlusion_window=0) for f in (near, far)]
    expected = (parts[0].scores(poses) + parts[1].scores(poses)) / 2
    assert torch.allclose(split.scores(poses), expected, atol=1e-6)
    assert not torch.allclose(split.scores(poses), RigObjective([frame], frame.T_cam_lidar).scores(poses), atol=1e-4)
    r = torch.zeros(3, requires_grad=True)
    split.scores(vec_to_transform(r, torch.zeros(3)) @ poses[1], 2.0).sum().backward()
    assert r.grad is not None and torch.isfinite(r.grad).all() and r.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="range_split_m must be None or > 0"):
        RigObjective([frame], frame.T_cam_lidar, range_split_m=0.0)


def test_each_cue_has_a_histogram_of_its_own_and_the_scores_are_their_mean(frame):
    poses = torch.stack([frame.T_cam_lidar] + [rotated(frame.T_cam_lidar, a, 0.5) for a in range(3)])
    default = RigObjective([frame], frame.T_cam_lidar)
    reflectance = RigObjective([frame], frame.T_cam_lidar, cues=("reflectance",))
    incidence = RigObjective([frame], frame.T_cam_lidar, cues=("incidence",))
    both = RigObjective([frame], frame.T_cam_lidar, cues=("reflectance", "incidence"))
    assert torch.equal(default.scores(poses), reflectance.scores(poses))
    expected = (reflectance.scores(poses) + incidence.scores(poses)) / 2
    torch.testing.assert_close(both.scores(poses), expected, atol=1e-6, rtol=0)
    assert not torch.allclose(incidence.scores(poses), reflectance.scores(poses), atol=1e-4)
    assert float(incidence.scores(poses)[0, 0]) > float(incidence.scores(poses)[1:, 0].max())  # peaks at the truth
    # The incidence needs no intensity column; point folds split both cues alike.
    bare = Frame(frame.image, frame.points[:, :3], frame.K, frame.T_cam_lidar, "bare")
    torch.testing.assert_close(
        RigObjective([bare], frame.T_cam_lidar, cues=("incidence",)).scores(poses), incidence.scores(poses)
    )
    assert both.scores(poses, folds=4).shape == (4, 4)
    r = torch.zeros(3, requires_grad=True)
    both.scores(vec_to_transform(r, torch.zeros(3)) @ poses[1], 2.0).sum().backward()
    assert r.grad is not None and torch.isfinite(r.grad).all() and r.grad.abs().sum() > 0
    for wrong in ((), ("colour",), ("incidence", "incidence")):
        with pytest.raises(ValueError, match="cues must be distinct names from"):
            RigObjective([frame], frame.T_cam_lidar, cues=wrong)


def test_scans_without_intensity_are_scored_by_their_surfaces_with_a_warning(frame):
    from kcalib.refine.rig_objective import cues_for

    bare = Frame(frame.image, frame.points[:, :3], frame.K, frame.T_cam_lidar, "bare")
    flat = Frame(
        frame.image,
        torch.cat([frame.points[:, :3], torch.ones(len(frame.points), 1)], 1),
        frame.K,
        frame.T_cam_lidar,
        "flat",
    )
    assert cues_for([frame, frame]) == ("reflectance",)
    with pytest.warns(
        UserWarning,
        match=r"2 of 3 scans have no intensity \(or a constant one\): bare, flat; the "
        "rotation is calibrated from the surfaces' incidence",
    ):
        assert cues_for([frame, bare, flat]) == ("incidence",)
