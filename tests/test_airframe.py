"""The airframe as a value: any planar quad layout, full inertia, per-rotor limits, files.

Each mixer and Euler-equation check compares against a second, independent computation
(r x F summed with numpy.cross; J^-1 (tau - w x J w) with numpy.linalg.solve).
"""
import json
import math

import casadi as ca
import numpy as np
import pytest
import torch

from rampnet.errors import ConfigError
from rampnet.quadrotor import Airframe, hummingbird, load_airframe, nominal_ode
from rampnet.quadrotor.dynamics import body_torque, hover_input
from rampnet.quadrotor.params import airframe_mismatch, eq8c_positions, layout_positions

X_FRAME = dict(name="x-frame", mass=2.5, inertia=(0.03, 0.032, 0.055),
               rotor_positions=layout_positions("x", 0.17), rotor_spin=(-1, 1, -1, 1),
               k_drag=0.016, rotor_max_thrust=(15.0,) * 4)


def _torque_reference(af: Airframe, u: np.ndarray) -> np.ndarray:
    """sum_i r_i x (0, 0, T_i) - s_i k T_i e_z, written from the physics, not the mixer."""
    tau = np.zeros(3)
    for (px, py), s, t in zip(af.rotor_positions, af.rotor_spin, u):
        tau += np.cross([px, py, 0.0], [0.0, 0.0, t])
        tau[2] -= s * af.k_drag * t
    return tau


def test_hummingbird_mixer_is_eq_8c_to_the_bit():
    af = hummingbird()
    rng = np.random.default_rng(0)
    for u in rng.uniform(0, 6, (50, 4)):
        t0, t1, t2, t3 = u
        arm, k = 0.17, af.k_drag
        eq8c = [arm * (-t0 - t1 + t2 + t3), arm * (-t0 + t1 + t2 - t3), k * (-t0 + t1 - t2 + t3)]
        assert body_torque(list(u), af) == eq8c  # exact: the same sums in the same order


@pytest.mark.parametrize("layout,spin", [("x", (1, -1, 1, -1)), ("+", (-1, 1, -1, 1)),
                                         ("eq8c", (1, -1, 1, -1))])
def test_mixer_equals_r_cross_f_for_layouts(layout, spin):
    af = Airframe(name=layout, rotor_positions=layout_positions(layout, 0.2), rotor_spin=spin)
    rng = np.random.default_rng(1)
    for u in rng.uniform(0, 5, (20, 4)):
        np.testing.assert_allclose(body_torque(list(u), af), _torque_reference(af, u),
                                   rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(af.mixer @ u, [u.sum(), *_torque_reference(af, u)],
                                   rtol=1e-13, atol=1e-15)


def test_asymmetric_arms_hover_without_torque():
    pos = ((0.22, 0.15), (-0.18, 0.17), (-0.2, -0.16), (0.19, -0.14))
    af = Airframe(name="asym", mass=1.2, rotor_positions=pos, rotor_spin=(1, -1, 1, -1),
                  k_drag=0.012, rotor_max_thrust=(8.0, 8.0, 7.5, 8.0))
    u = hover_input(af)
    assert not np.allclose(u, u.mean())  # unequal arms: unequal hover thrusts
    np.testing.assert_allclose(_torque_reference(af, u), 0.0, atol=1e-12)
    assert math.isclose(u.sum(), af.mass * af.gravity, rel_tol=1e-12)
    np.testing.assert_array_equal(af.max_thrusts, [8.0, 8.0, 7.5, 8.0])
    assert af.max_thrust == 8.0


def test_full_inertia_euler_equation_in_every_array_kind():
    af = Airframe(**{**X_FRAME, "inertia_products": (0.002, -0.001, 0.0015)})
    rng = np.random.default_rng(2)
    x = np.zeros(13)
    x[3:7] = [0.9, 0.1, -0.2, 0.3] / np.linalg.norm([0.9, 0.1, -0.2, 0.3])
    x[10:13] = rng.normal(size=3)
    u = rng.uniform(3, 9, 4)
    dw = nominal_ode(x, u, af)[10:13]
    J, w = af.inertia_matrix, x[10:13]
    ref = np.linalg.solve(J, _torque_reference(af, u) - np.cross(w, J @ w))
    np.testing.assert_allclose(dw, ref, rtol=1e-12)
    xs, us = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    f = ca.Function("f", [xs, us], [nominal_ode(xs, us, af)])
    np.testing.assert_allclose(np.asarray(f(x, u)).ravel(), nominal_ode(x, u, af), rtol=1e-12)
    xt = torch.tensor(x)
    np.testing.assert_allclose(nominal_ode(xt, torch.tensor(u), af).numpy(),
                               nominal_ode(x, u, af), rtol=1e-12)


def test_diagonal_inertia_keeps_the_principal_axes_formula():
    af = hummingbird()
    assert af.principal_axes
    x = np.r_[0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0.3, -0.2, 0.5]
    jx, jy, jz = af.inertia
    wx, wy, wz = x[10:13]
    tx, ty, tz = body_torque([1.0, 2.0, 1.5, 1.7], af)
    assert nominal_ode(x, np.array([1.0, 2.0, 1.5, 1.7]), af)[10] == (tx - (jz - jy) * wy * wz) / jx


@pytest.mark.parametrize("kw,field", [
    (dict(k_drag=0.0), "Airframe.k_drag"),
    (dict(rotor_spin=(1, 1, -1, -1)), "Airframe.rotor_spin"),       # adjacent pairs, Eq. 8c
    (dict(rotor_spin=(1, 1, 1, 1)), "Airframe.rotor_spin"),
    (dict(rotor_positions=((0.1, 0.0), (0.2, 0.0), (-0.1, 0.0), (-0.2, 0.0))),
     "Airframe.rotor_positions"),                                     # collinear
    (dict(inertia=(0.001, 0.001, 0.05)), "Airframe.inertia"),        # triangle inequality
    (dict(inertia_products=(0.01, 0.0, 0.0)), "Airframe.inertia_products"),
    (dict(mass=3.0), "Airframe.mass"),                                # 4 x 6 N cannot hold it
    (dict(rotor_max_thrust=(6.0, 6.0, -1.0, 6.0)), "Airframe.rotor_max_thrust"),
    (dict(motor_time_constant=-0.1), "Airframe.motor_time_constant"),
    (dict(name=""), "Airframe.name"),
])
def test_unflyable_airframes_are_config_errors_naming_the_field(kw, field):
    with pytest.raises(ConfigError) as err:
        Airframe(**kw)
    assert err.value.args[0].startswith(field) or field in str(err.value)
    assert not isinstance(err.value, np.linalg.LinAlgError)


def test_legacy_dict_with_arm_length_loads_as_the_eq8c_layout():
    legacy = {"name": "hummingbird", "mass": 0.68 + 4 * 0.009, "arm_length": 0.17, "k_drag": 8.06428e-05,
              "inertia": [0.007, 0.007, 0.012], "rotor_constant": 8.54858e-06,
              "max_rotor_speed": 838.0, "gravity": 9.81}
    af = Airframe.from_dict(legacy)
    assert af == hummingbird()
    assert af.rotor_positions == eq8c_positions(0.17)
    assert airframe_mismatch(hummingbird(), legacy) is None
    assert "arm" in airframe_mismatch(hummingbird(), {**legacy, "arm_length": 0.2}) \
        or "rotor_positions" in airframe_mismatch(hummingbird(), {**legacy, "arm_length": 0.2})
    assert Airframe.from_dict(hummingbird().to_dict()) == hummingbird()


def test_airframe_files_toml_and_json(tmp_path):
    toml = tmp_path / "x.toml"
    toml.write_text('name = "x-frame"\nmass = 2.5\ninertia = [[0.03, 0, 0], [0, 0.032, 0], '
                    '[0, 0, 0.055]]\nlayout = "x"\narm_length = 0.17\n'
                    'rotor_spin = [-1, 1, -1, 1]\nthrust_to_torque = 0.016\nmax_thrust = 15.0\n')
    af = load_airframe(toml)
    assert af == Airframe(**X_FRAME)
    js = tmp_path / "x.json"
    js.write_text(json.dumps(af.to_dict()))
    assert load_airframe(js) == af


@pytest.mark.parametrize("text,needle", [
    ('name = "a"\nmass = 1.0\nmas = 2\n', "did you mean 'mass'"),
    ('mass = 1.0\n', "'name'"),
    ('name = "a"\nmass = 1.0\nlayout = "x"\n', "arm_length"),
    ('name = "a"\nmass = 1.0\nlayout = "h"\narm_length = 0.2\n', "'x', '+' or 'eq8c'"),
    ('name = "a"\nmass = 1.0\nthrust_to_torque = 0\n', "k_drag"),
    ('name = "a"\nmass = [1\n', "valid TOML"),
])
def test_bad_airframe_files_name_the_rule(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=None) as err:
        load_airframe(path)
    assert needle in str(err.value)
