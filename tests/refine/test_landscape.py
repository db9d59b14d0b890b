import pytest

from kcalib.refine import RigObjective, landscape
from tests.refine.conftest import rotated


def test_landscape_judges_each_axis_on_real_frames(kitti):
    T = kitti[0].T_cam_lidar
    check = landscape(RigObjective(kitti, T), T, pair_steps=5)
    assert set(check.axes) == {"tx", "ty", "tz", "rx", "ry", "rz"} and len(check.pairs) == 3
    for axis in ("rx", "ry", "rz"):
        assert check.axes[axis].verdict == "ok", check.summary()
    assert abs(check.axes["tx"].peak) < 3.0 and abs(check.axes["ty"].peak) < 3.0
    moved = rotated(T, 1, 1.0)  # 1 deg about the camera's vertical axis (yaw)
    check = landscape(RigObjective(kitti, moved), moved, pair_steps=0)
    assert check.worst_axis == "ry" and -1.3 < check.axes["ry"].peak < -0.7, check.summary()
    record = check.to_dict()
    assert record["worst_axis"] == "ry" and len(record["axes"]["tz"]["per_frame"]) == 3
    with pytest.raises(ValueError, match="trans_step_m"):
        landscape(RigObjective(kitti, T), T, trans_step_m=0.0)
