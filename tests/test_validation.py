import warnings

import numpy as np
import pytest

from robocal.errors import BoundsError, DataError, RobocalError, ShapeError, UnitsWarning
from robocal.validation import check_bounds, check_joints, check_same_length, check_seed


def test_errors_pair_with_builtins():
    assert issubclass(DataError, ValueError) and issubclass(DataError, RobocalError)
    assert issubclass(BoundsError, ValueError)


def test_check_joints_shape_nan_and_degrees():
    q = check_joints([0.1] * 6, 6)
    assert q.shape == (1, 6)
    with pytest.raises(ShapeError, match="6 columns, got 5"):
        check_joints(np.zeros((3, 5)), 6)
    with pytest.raises(DataError, match=r"row\(s\) 1"):
        check_joints([[0.0] * 6, [np.nan] + [0.0] * 5], 6)
    with pytest.warns(UnitsWarning, match="look like degrees"):
        check_joints([[90.0, 0, 0, 0, 0, 0]], 6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_joints([[300.0, 1.0]], 2, revolute=np.array([False, True]))  # prismatic mm is fine


def test_check_same_length():
    assert check_same_length(q=np.zeros((3, 2)), y=np.zeros(3)) == 3
    with pytest.raises(ShapeError, match="q has 3, y has 4"):
        check_same_length(q=np.zeros((3, 2)), y=np.zeros(4))


def test_check_bounds():
    lb, ub = check_bounds(-1, 1, dim=3)
    assert lb.shape == (3,)
    with pytest.raises(BoundsError, match=r"lb > ub in dimension\(s\) 1"):
        check_bounds([0, 2], [1, 1])
    with pytest.raises(BoundsError, match="finite"):
        check_bounds([0, -np.inf], [1, 1])
    with pytest.raises(BoundsError, match="length 2 but the problem has 3"):
        check_bounds([0, 0], [1, 1], dim=3)


def test_check_seed():
    g = np.random.default_rng(1)
    assert check_seed(g) is g
    assert check_seed(5).integers(100) == np.random.default_rng(5).integers(100)
    with pytest.raises(DataError):
        check_seed("abc")
    with pytest.raises(DataError, match="non-negative"):
        check_seed(-1)
    with pytest.raises(DataError, match="non-negative"):
        check_seed(True)
    assert check_seed(np.int64(3)).integers(100) == np.random.default_rng(3).integers(100)


def test_check_joints_reads_the_joint_limits_before_warning_about_degrees():
    """An IRB 120's joint 6 turns +-400 deg: 380 deg in radians is no sign of degrees there; beyond its limit,
    or on a joint limited to +-2 pi, it still warns."""
    import warnings

    import numpy as np

    from robocal.errors import UnitsWarning
    from robocal.robots import get
    from robocal.validation import check_joints

    rb = get("abb_irb120")
    q = np.zeros((3, 6))
    q[:, 5] = np.deg2rad(380.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnitsWarning)
        check_joints(q, 6, "q", rb.revolute, rb.limits)
    with pytest.warns(UnitsWarning, match="degrees"):
        check_joints(q, 6, "q", rb.revolute)  # without the limits: 2 pi
    q[:, 5] = np.deg2rad(420.0)
    with pytest.warns(UnitsWarning, match="degrees"):
        check_joints(q, 6, "q", rb.revolute, rb.limits)
    q = np.zeros((3, 6))
    q[:, 1] = 7.0
    with pytest.warns(UnitsWarning, match="degrees"):
        check_joints(q, 6, "q", rb.revolute, rb.limits)
