"""The MuJoCo check (``diffgait.mujoco_sim``): the model it writes, and the swimming it reports.

The robot is the fish-like four-link body of ``experiments/validate_multibody.py`` (head 120 mm,
links 60, 55, 50, 45 mm, widths and heights tapering 40 -> 12 mm, 0.45 kg) on its carangiform
envelope ``(0.02 - 0.0825 X + 0.1625 X^2) L``; gaits come from ``chain.chain_harmonics``.
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from diffgait import chain, gaits, multibody, waves
from diffgait import mujoco_sim as ms

ROOT = Path(__file__).resolve().parents[1]
LENGTHS = np.array([0.120, 0.060, 0.055, 0.050, 0.045])
L = float(LENGTHS.sum())
SIZES = np.linspace(0.040, 0.012, 5)
MASS = 0.45
SLOW_RMS_DEG, SLOW_PEAK_DEG, SLOW_LAG_DEG = 0.25, 0.5, 1.0  # the servos on a 0.25 Hz gait


def fish(mass=MASS, lengths=LENGTHS):
    return multibody.SerialBody(jnp.asarray(lengths), jnp.asarray(SIZES), jnp.asarray(SIZES), jnp.asarray(mass))


def harmonics(frequency=1.0, wavelength=L, backward=False, n=5):
    envelope = waves.PolynomialEnvelope(np.array([0.02 * L, -0.0825, 0.1625 / L]))
    params = gaits.GaitParams(envelope, jnp.asarray(wavelength), jnp.asarray(frequency), backward=backward)
    return chain.chain_harmonics(chain.Chain(jnp.asarray(LENGTHS[1:]), base=jnp.asarray(LENGTHS[0])), params, n)


def mirrored(h):
    """Every angle negated: ``-theta = -mean + sum A sin(. + phi + pi)``."""
    return h._replace(mean=-h.mean, phase=h.phase + math.pi)


def turning(h, offset=0.15):
    return h._replace(mean=h.mean + offset)


@pytest.fixture(scope="module")
def forward():
    return ms.simulate(fish(), harmonics(), 1.0)


def _ids(m, kind, names):
    return [mujoco.mj_name2id(m, kind, n) for n in names]


def test_mjcf_loads_with_the_robots_bodies_joints_actuators_and_mass(tmp_path):
    body = fish()
    out = tmp_path / "models" / "fish.xml"
    vol = SIZES * SIZES * LENGTHS
    share = MASS * vol / vol.sum()
    models = {}
    for mode in ms.ADDED_MASS:
        m = models[mode] = mujoco.MjModel.from_xml_string(ms.mjcf(body, timestep=5e-4, added_mass=mode))
        assert (m.nbody, m.njnt, m.nu, m.nq) == (1 + 5, 3 + 4, 4, 7), mode
        seg = _ids(m, mujoco.mjtObj.mjOBJ_GEOM, [f"seg{k}" for k in range(5)])
        np.testing.assert_allclose(m.geom_size[seg], np.stack([LENGTHS, SIZES, SIZES], 1) / 2, rtol=1e-9)
        assert np.all(m.geom_type[seg] == mujoco.mjtGeom.mjGEOM_ELLIPSOID)
        np.testing.assert_allclose(m.geom_fluid[seg, 0], 1.0)  # the ellipsoid fluid model is on
        np.testing.assert_allclose(m.geom_fluid[seg, 1:6], np.tile(ms.FLUIDCOEF, (5, 1)), rtol=1e-9)
        # each segment is the robot's volume share, plus (complete) the water's lateral added mass
        water = m.opt.density * m.geom_fluid[seg, 7] if mode == "complete" else 0.0
        np.testing.assert_allclose(m.body_mass[1:] - water, share, rtol=1e-5)
        assert float(np.sum(m.body_mass[1:] - water)) == pytest.approx(MASS, rel=1e-5)
        np.testing.assert_allclose(m.body_ipos[1:, 0], LENGTHS / 2)  # centres half a length behind the joints
        kp, kv = ms.servo_gains(body, added_mass=mode)
        np.testing.assert_allclose(m.actuator_gainprm[:, 0], kp, rtol=1e-9)
        np.testing.assert_allclose(m.actuator_biasprm[:, 1:3], np.stack([-kp, -kv], 1), rtol=1e-9)
    assert (m.opt.density, m.opt.viscosity, m.opt.timestep) == (1000.0, 1e-3, 5e-4)
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    # joint 1 sits one head length behind the nose; the joints are z hinges, the root slides in x, y
    j1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link1")
    assert m.body_pos[j1, 0] == pytest.approx(LENGTHS[0])
    assert list(m.jnt_type) == [mujoco.mjtJoint.mjJNT_SLIDE] * 2 + [mujoco.mjtJoint.mjJNT_HINGE] * 5
    np.testing.assert_array_equal(m.jnt_axis[2:], np.tile([0, 0, 1.0], (5, 1)))
    # the file simulate writes for the viewer is the same model, written whole
    mask = os.umask(0o022)
    try:
        ms.simulate(body, harmonics(2.0), 2.0, seconds=3.0, min_cycles=1, average_cycles=1, mjcf_out=out)
    finally:
        os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o644  # the mode a plain open gives under the umask, as every output
    m2 = mujoco.MjModel.from_xml_path(str(out))
    assert (m2.nbody, m2.njnt, m2.nu) == (6, 7, 4)
    np.testing.assert_allclose(m2.body_mass, models["complete"].body_mass, rtol=1e-9)
    assert [p.name for p in out.parent.iterdir()] == ["fish.xml"]


@pytest.mark.parametrize("semi_axes", [(0.06, 0.02, 0.02), (0.085, 0.0225, 0.035), (0.03, 0.025, 0.04),
                                       (0.2, 0.005, 0.05), (0.05, 0.05, 0.05)])
def test_added_mass_is_mujocos_own(semi_axes):
    xml = (f"<mujoco><option density='1000'/><worldbody><body><freejoint/><geom type='ellipsoid' "
           f"size='{' '.join(map(str, semi_axes))}' fluidshape='ellipsoid'/></body></worldbody></mujoco>")
    m = mujoco.MjModel.from_xml_string(xml)
    mass, inertia = ms.ellipsoid_added_mass(semi_axes)
    np.testing.assert_allclose(mass, 1000 * m.geom_fluid[0, 6:9], rtol=1e-5)
    np.testing.assert_allclose(inertia, 1000 * m.geom_fluid[0, 9:12], rtol=1e-5, atol=1e-12)
    if len(set(semi_axes)) == 1:  # a sphere: half the displaced water, no added inertia
        np.testing.assert_allclose(mass, 1000 * 4 / 3 * math.pi * semi_axes[0] ** 3 / 2, rtol=1e-9)


def test_traced_semi_axes_give_the_same_added_mass_and_its_derivative():
    import jax

    axes = (0.14, 0.0357, 0.0357)  # knifefish8's hull: the fin's length by the drag area's circle
    mass, inertia = ms.ellipsoid_added_mass(axes)

    @jax.jit
    def of(b):  # the section's radius traced, as a calibration's drag area traces it (finbody.preset_hull)
        m, i = ms.ellipsoid_added_mass([axes[0], b, b])
        return jnp.concatenate([m, i])

    got = of(axes[1])
    np.testing.assert_allclose(np.asarray(got), np.concatenate([mass, inertia]), rtol=1e-13, atol=1e-15)
    h = 1e-7  # central differences of the numpy path, an independent derivative
    fd = (np.concatenate(ms.ellipsoid_added_mass([axes[0], axes[1] + h, axes[1] + h]))
          - np.concatenate(ms.ellipsoid_added_mass([axes[0], axes[1] - h, axes[1] - h]))) / (2 * h)
    # finite (no NaN from the 0 / 0 of the inertia about the axis of symmetry) and the differences'
    np.testing.assert_allclose(np.asarray(jax.jit(jax.jacfwd(of))(axes[1])), fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("speed", [0.01, 0.05])
def test_mujocos_drag_and_lift_scale_as_speed_squared_on_small_slow_segments(speed):
    """The tail link (45 x 12 x 12 mm) at 1-5 cm/s and 25 deg off its axis, not turning, in
    inviscid water: every fluid force is quadratic in the speed. MuJoCo before 3.14 clamped
    its projection terms (order size^8 speed^2) here and broke this."""
    r = (LENGTHS[-1] / 2, SIZES[-1] / 2, SIZES[-1] / 2)
    xml = (f"<mujoco><option density='1000' viscosity='0'/><worldbody><body><joint type='slide' axis='1 0 0'/>"
           f"<joint type='slide' axis='0 1 0'/><geom type='ellipsoid' size='{r[0]} {r[1]} {r[2]}' mass='0.01' "
           f"fluidshape='ellipsoid' fluidcoef='{' '.join(map(str, ms.FLUIDCOEF))}'/></body></worldbody></mujoco>")
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    forces = []
    for v in (speed, 2 * speed):
        d.qvel[:] = v * np.array([-math.cos(0.44), -math.sin(0.44)])
        mujoco.mj_forward(m, d)
        forces.append(d.qfrc_passive.copy())
    assert np.linalg.norm(forces[0]) > 0
    np.testing.assert_allclose(forces[1], 4 * forces[0], rtol=1e-9)


def test_an_old_mujoco_is_refused(monkeypatch):
    monkeypatch.setattr(mujoco, "__version__", "3.13.0")
    with pytest.raises(ValueError, match="older than 3.14"):
        ms.check_available()
    monkeypatch.setattr(mujoco, "__version__", "3.14.0")
    assert ms.check_available() is mujoco


def test_segment_velocities_match_mujocos_kinematics():
    m = mujoco.MjModel.from_xml_string(ms.mjcf(fish()))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    d.qpos[:] = rng.normal(size=m.nq) * 0.5
    d.qvel[:] = rng.normal(size=m.nv)
    mujoco.mj_forward(m, d)
    e, _, om, v = ms._segment_velocities(d.qpos, d.qvel, LENGTHS)
    seg = _ids(m, mujoco.mjtObj.mjOBJ_BODY, ["head"] + [f"link{k}" for k in range(1, 5)])
    res = np.zeros(6)
    for k, b in enumerate(seg):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)  # at the centre, world axes
        np.testing.assert_allclose(res[2], om[k], atol=1e-12)
        np.testing.assert_allclose(res[3:5], v[k], atol=1e-12)
        np.testing.assert_allclose(d.ximat[b].reshape(3, 3)[:2, 0], e[k], atol=1e-12)


@pytest.mark.parametrize("mode,bound", [("complete", 0.01), ("mujoco", None)])
def test_in_potential_flow_the_completed_model_conserves_momentum(mode, bound):
    """Drag, lift and viscosity off, the water only as added mass: robot and water start at rest,
    so their momentum ``sum_k m_k v_k + R_k M_A,k R_k^T v_k`` stays zero (Kirchhoff), to the
    one-step lag of the axial term. MuJoCo as it ships drops ``-M_A dv/dt`` and loses it."""
    body = fish()
    r = ms.simulate(body, harmonics(2.0), 2.0, seconds=3.0, fluidcoef=(0, 0, 0, 0, 0), viscosity=0.0, added_mass=mode,
                    keep_trace=True)
    lengths, widths, heights, masses = ms._geometry(body)
    am, _ = ms.ellipsoid_added_mass(np.stack([lengths, widths, heights], 1) / 2)
    total, scale = [], []
    for q, qd in zip(r.trace["qpos"][::20], r.trace["qvel"][::20]):
        e, n, _, v = ms._segment_velocities(q, qd, lengths)
        p = (masses[:, None] * v + am[:, :1] * np.sum(v * e, 1)[:, None] * e
             + am[:, 1:2] * np.sum(v * n, 1)[:, None] * n)
        total.append(p.sum(0))
        scale.append(np.abs(p).sum())
    drift = np.max(np.abs(total)) / np.max(scale)
    if bound is not None:
        assert drift < bound, drift
    else:
        assert drift > 0.1, drift


def test_servo_gains_follow_the_stated_bandwidth():
    body = fish()
    kp, kv = ms.servo_gains(body, added_mass="mujoco")
    # the tail joint carries only the last link: I = m (l^2 + w^2) / 20 + m (l / 2)^2
    vol = SIZES * SIZES * LENGTHS
    m_tail = MASS * vol[-1] / vol.sum()
    inertia = m_tail * (LENGTHS[-1] ** 2 + SIZES[-1] ** 2) / 20 + m_tail * (LENGTHS[-1] / 2) ** 2
    w = 2 * math.pi * ms.SERVO_HZ
    assert kp[-1] == pytest.approx(inertia * w**2, rel=1e-12)
    assert kv[-1] == pytest.approx(2 * ms.DAMPING_RATIO * inertia * w, rel=1e-12)
    assert np.all(np.diff(kp) < 0)  # more body behind the joints nearer the head
    # with the water's added mass and yaw inertia on the tail link
    mass, yaw = ms.ellipsoid_added_mass([LENGTHS[-1] / 2, SIZES[-1] / 2, SIZES[-1] / 2])
    loaded = inertia + yaw[2] + mass[1] * (LENGTHS[-1] / 2) ** 2
    assert ms.servo_gains(body)[0][-1] == pytest.approx(loaded * w**2, rel=1e-12)
    kp2, kv2 = ms.servo_gains(body, kp=2.0, kv=[0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(kp2, 2.0)
    np.testing.assert_array_equal(kv2, [0.1, 0.2, 0.3, 0.4])


def test_joint_targets_are_the_harmonic_drive():
    h = harmonics(1.3, wavelength=0.7)
    t = np.linspace(0.0, 2.0, 37)
    np.testing.assert_allclose(ms.joint_targets(t, h, 1.3), np.asarray(chain.harmonic_drive(jnp.asarray(t), h, 1.3)),
                               rtol=0, atol=1e-12)


def test_a_forward_wave_swims_forward_and_the_backward_wave_backward(forward):
    # the slow backward drift takes a minute from rest: start it near its speed
    back = ms.simulate(fish(), harmonics(backward=True), 1.0, initial_speed=-0.012)
    assert forward.speed > 0.01 and back.speed < -0.005, (forward.speed, back.speed)
    for r in (forward, back):
        assert r.converged and r.warnings == ()
        assert abs(r.heading_rate) < 0.05 * abs(r.speed) / L  # a symmetric gait: a turn radius over 20 L
        assert np.all(r.torque_peak > 0) and np.all(r.torque_rms < r.torque_peak) and r.power > 0
        assert 0 < r.yaw_recoil < math.radians(10) and 0 < r.lateral_recoil < 0.02


def test_a_mirrored_gait_turns_the_other_way_at_the_same_speed():
    h = turning(harmonics(2.0))
    right = ms.simulate(fish(), h, 2.0, seconds=8.0)
    left = ms.simulate(fish(), mirrored(h), 2.0, seconds=8.0)
    # a positive mean bend curls the tail toward +y: the body swims along its own arc, which seen
    # from +z turns it clockwise
    assert right.heading_rate < -0.05
    assert left.heading_rate == pytest.approx(-right.heading_rate, rel=1e-6)
    assert left.speed == pytest.approx(right.speed, rel=1e-6) and right.speed > 0
    np.testing.assert_allclose(left.torque_rms, right.torque_rms, rtol=1e-6)


def test_the_servos_track_a_slow_gait():
    r = ms.simulate(fish(), harmonics(0.25), 0.25, seconds=32.0)
    assert np.all(r.tracking_rms_deg < SLOW_RMS_DEG), r.tracking_rms_deg
    assert np.all(r.tracking_peak_deg < SLOW_PEAK_DEG), r.tracking_peak_deg
    assert np.all((0 < r.phase_lag_deg) & (r.phase_lag_deg < SLOW_LAG_DEG)), r.phase_lag_deg
    np.testing.assert_allclose(r.amplitude_ratio, 1.0, atol=0.005)


def test_the_lag_grows_with_frequency_as_a_second_order_servo(forward):
    # 2 zeta f / f_n rad at f << f_n: 2.3 deg at 1 Hz with the defaults (module doc)
    expected = math.degrees(2 * ms.DAMPING_RATIO * 1.0 / ms.SERVO_HZ)
    np.testing.assert_allclose(forward.phase_lag_deg, expected, rtol=0.15)


def test_no_joint_motion_stays_at_rest():
    h = harmonics()
    still = h._replace(mean=jnp.zeros(4), amplitude=jnp.zeros_like(h.amplitude))
    r = ms.simulate(fish(), still, 1.0, seconds=6.0)
    assert r.speed == 0.0 and r.heading_rate == 0.0 and r.power == 0.0
    np.testing.assert_array_equal(r.torque_peak, 0.0)
    np.testing.assert_array_equal(r.tracking_peak_deg, 0.0)


def test_halving_the_timestep_moves_the_speed_under_one_percent():
    h = harmonics(2.0)
    a = ms.simulate(fish(), h, 2.0)
    b = ms.simulate(fish(), h, 2.0, timestep=a.timestep / 2)
    assert b.timestep == pytest.approx(a.timestep / 2)
    assert b.speed == pytest.approx(a.speed, rel=0.01)


def test_a_gait_the_servos_cannot_track_is_reported_and_refused_when_strict():
    h = harmonics(6.0)
    big = h._replace(amplitude=h.amplitude * 3)
    r = ms.simulate(fish(), big, 6.0, seconds=2.0)
    assert np.max(r.tracking_rms_deg) > ms.MAX_TRACKING_ERROR_DEG
    assert any("misses the table" in w for w in r.warnings)
    with pytest.raises(ValueError, match="misses the table"):
        ms.simulate(fish(), big, 6.0, seconds=2.0, strict=True)
    # a stall torque far under what the gait needs
    weak = ms.simulate(fish(), harmonics(2.0), 2.0, seconds=4.0, torque_limit=1e-4)
    assert any("misses the table" in w for w in weak.warnings)


def test_an_unstable_run_is_one_line_error_not_a_nan_speed():
    with pytest.raises(ValueError, match="non-finite or unstable") as e:
        ms.simulate(fish(), harmonics(), 1.0, seconds=6.0, kp=1e5)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("body,match", [
    (multibody.SerialBody(jnp.asarray([0.1, 0.0]), jnp.ones(2) * 0.02, jnp.ones(2) * 0.02, jnp.asarray(0.3)),
     r"lengths\[1\] = 0 m \(segment 1, link 1\)"),
    (multibody.SerialBody(jnp.asarray([0.1, 0.1]), jnp.asarray([0.02, jnp.nan]), jnp.ones(2) * 0.02,
                          jnp.asarray(0.3)), r"widths\[1\]"),
    (multibody.SerialBody(jnp.asarray([0.1, 0.1, 0.1]), jnp.ones(2) * 0.02, jnp.ones(3) * 0.02, jnp.asarray(0.3)),
     "one entry per segment"),
    (multibody.SerialBody(jnp.asarray([0.1, 0.1]), jnp.ones(2) * 0.02, jnp.ones(2) * 0.02, jnp.asarray(-1.0)),
     "mass"),
    (multibody.SerialBody(jnp.asarray([0.1]), jnp.ones(1) * 0.02, jnp.ones(1) * 0.02, jnp.asarray(0.3)),
     "at least 2 segments"),
])
def test_bad_bodies_are_one_line_errors(body, match):
    with pytest.raises(ValueError, match=match):
        ms.mjcf(body)


def test_a_body_mujoco_cannot_build_and_a_mismatched_gait_are_refused():
    tiny = multibody.SerialBody(jnp.full(2, 1e-9), jnp.full(2, 1e-9), jnp.full(2, 1e-9), jnp.asarray(1e-9))
    one = chain.JointHarmonics(jnp.zeros(1), jnp.zeros((1, 1)), jnp.zeros((1, 1)), jnp.zeros(1), jnp.zeros(1))
    with pytest.raises(ValueError, match="MuJoCo cannot build this body"):
        ms.simulate(tiny, one, 1.0)
    with pytest.raises(ValueError, match="4 joints"):
        ms.simulate(fish(), one, 1.0)
    h = harmonics()
    with pytest.raises(ValueError, match="not finite"):
        ms.simulate(fish(), h._replace(phase=h.phase.at[0, 0].set(jnp.nan)), 1.0)
    with pytest.raises(ValueError, match="frequency"):
        ms.simulate(fish(), h, 0.0)
    with pytest.raises(ValueError, match="period"):
        ms.simulate(fish(), h, 1.0, seconds=2.0)


def test_without_mujoco_the_module_imports_and_says_how_to_install(monkeypatch):
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "import jax.numpy as jnp\n"
            "from diffgait import mujoco_sim, multibody\n"
            "b = multibody.SerialBody(jnp.ones(2) * 0.1, jnp.ones(2) * 0.02, jnp.ones(2) * 0.02, jnp.asarray(0.3))\n"
            "assert '<mujoco' in mujoco_sim.mjcf(b)\n"
            "try:\n    mujoco_sim.check_available()\nexcept ValueError as e:\n    print(e)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "MuJoCo is not installed; install it with: pip install 'diffgait[mujoco]'"
