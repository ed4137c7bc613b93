"""The command map and its C gait generator: the drive each cell plays is the robot's own joint
table (plus the bias), every chosen gait is within every servo limit (numpy on a fine grid, and
the free-swimming model's torques), each cell holds the nearest candidate, or the least-power of
the nearly as near (brute force),
the compiled generator plays the drive to 1e-4 deg and blends a command change with no jump
(against a numpy replay of its recurrences), a command outside the map is clamped and said once.

One tiny family (54 candidates) and a 3 x 3 grid on carangiform4, evaluated once per run; on
knifefish8 (its hull swimming free, ``diffgait.finbody``) 18 candidates: both turning sides, the
mirror pairs, the header playing the rays."""

import json
import shutil
import subprocess

import jax.numpy as jnp
import numpy as np
import pytest

from diffgait import chain, commandmap, gaits, multibody, robots
from tests._cli import one_line, run

P = robots.resolve("carangiform4", None)
LEVELS = dict(scales=(0.75, 1.0), m_levels=(0.5, 1.0, 2.0), bias_deg=(-10.0, 0.0, 10.0))
TABLE = commandmap.candidate_table(P, frequencies=3, **LEVELS)
DT = 1.0 / 250.0


@pytest.fixture(scope="module")
def ev():
    return commandmap.evaluate(P, TABLE)


@pytest.fixture(scope="module")
def cmap(ev):
    return commandmap.command_map(P, 3, 3, table=TABLE)


def _compile(tmp_path, header: str, main: str, *flags) -> list[str]:
    cc = shutil.which("cc")
    assert cc is not None, "a C compiler (cc) is part of this project's test machine"
    (tmp_path / "map.h").write_text(header, encoding="utf-8")
    (tmp_path / "main.c").write_text('#include <stdio.h>\n#include "map.h"\n' + main)
    build = subprocess.run([cc, "-std=c99", "-trigraphs", "-pedantic", "-Wall", "-Wextra", "-Werror", *flags,
                            "-o", str(tmp_path / "prog"), str(tmp_path / "main.c"), "-lm"],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    out = subprocess.run([str(tmp_path / "prog")], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


def _harmonics(cmap, i, j):
    z = jnp.zeros(len(cmap.joints))
    return chain.JointHarmonics(jnp.asarray(cmap.mean[i, j]), jnp.asarray(cmap.amplitude[i, j]),
                                jnp.asarray(cmap.phase[i, j]), z, z)


@pytest.mark.slow
def test_the_drive_is_the_robots_joint_table_plus_the_bias(ev):
    """The harmonics a candidate plays reproduce ``chain.preset_angles`` of the unbiased gait (what
    ``export`` sends the servos) plus the bias on every joint, between the samples they were taken on."""
    import dataclasses

    base = commandmap._base(P)
    t = jnp.asarray(np.linspace(0.0, 3.7, 101))
    for k in (0, 14, 41):
        assert TABLE[k, 3] != 0
        gait = dataclasses.replace(commandmap._gait(P, base, jnp.asarray(TABLE[k])), bias=None)
        want = np.asarray(chain.preset_angles(t, P, gait, "paper")) + TABLE[k, 3]
        h = chain.JointHarmonics(jnp.asarray(ev.mean[k]), jnp.asarray(ev.amplitude[k]), jnp.asarray(ev.phase[k]),
                                 None, None)
        got = np.asarray(chain.harmonic_drive(t, h, TABLE[k, 0]))
        np.testing.assert_allclose(got, want, atol=1e-9)
        np.testing.assert_allclose(commandmap.drive_angles(t, ev.mean[k], ev.amplitude[k], ev.phase[k], TABLE[k, 0]),
                                   want, atol=1e-9)


@pytest.mark.slow
def test_each_cell_holds_the_nearest_candidate_or_the_least_power_of_the_nearly_as_near(ev, cmap):
    """Brute force over the candidates, cell by cell, and the boundary column by column."""
    kept = ev.kept
    (tu, tr), N, M = cmap.tolerance, *cmap.shape
    assert N == 3 and M == 3 and 0 < cmap.kept < len(TABLE)
    assert cmap.heading_rates[1] == 0 and cmap.heading_rates[2] == pytest.approx(np.max(np.abs(ev.heading_rate[kept])))
    for j in range(M):
        col = kept & (np.abs(ev.heading_rate - cmap.heading_rates[j]) <= tr * (1 + 1e-9))
        assert cmap.speed_range[j] == pytest.approx([ev.speed[col].min(), ev.speed[col].max()])
        for i in range(N):
            d = np.maximum(np.abs(ev.speed - cmap.speeds[i]) / tu, np.abs(ev.heading_rate - cmap.heading_rates[j]) / tr)
            cell = kept & (d <= 1 + 1e-9)
            assert cmap.reachable[i, j] == cell.any()
            if cell.any():
                c = cmap.choice[i, j]
                near = cell & (d <= d[cell].min() + commandmap.MATCH + 1e-9)
                assert near[c] and cmap.power[i, j] == ev.power[near].min()
                assert abs(cmap.speed[i, j] - cmap.speeds[i]) <= tu * (1 + 1e-9)
            else:  # the gait of the nearest reachable cell
                a, b = cmap.plays[i, j]
                assert cmap.reachable[a, b] and cmap.choice[i, j] == cmap.choice[a, b]
                steps = [(a2 - i) ** 2 + (b2 - j) ** 2 for a2, b2 in zip(*np.nonzero(cmap.reachable))]
                assert (a - i) ** 2 + (b - j) ** 2 == min(steps)
    # the mirror pair (bias and m <-> 1/m) turns the other way at the same cost
    np.testing.assert_array_equal(cmap.reachable, cmap.reachable[:, ::-1])
    np.testing.assert_allclose(cmap.power, cmap.power[:, ::-1], rtol=1e-6)
    assert cmap.heading_rate[1, 2] > 0.1 and cmap.gait[1, 2, 3] < 0  # left: a negative bend (multibody's rudder sign)


@pytest.mark.slow
def test_the_maps_gaits_are_within_every_servo_limit(cmap):
    """numpy on 2048 instants a period (the map checked 64) for the angles and their rates (with
    the reserve for blends), and the free-swimming model run again, alone, for the torques."""
    lim, speed_lim = cmap.limits, P.speed_limit
    for i, j in zip(*np.nonzero(cmap.reachable)):
        f = cmap.gait[i, j, 0]
        theta = commandmap.drive_angles(np.arange(2048) / (2048 * f), cmap.mean[i, j], cmap.amplitude[i, j],
                                        cmap.phase[i, j], f)
        assert np.all(np.max(np.abs(theta), axis=0) <= lim), (i, j)
        assert _own_peak_rate(cmap, i, j) <= (1 - commandmap.RATE_RESERVE) * speed_lim * (1 + 1e-3), (i, j)
    i, j = np.unravel_index(np.argmin(np.where(cmap.reachable, cmap.margin, np.inf)), cmap.shape)
    res = multibody.swim(multibody.preset_body(P), _harmonics(cmap, i, j), cmap.gait[i, j, 0],
                         fluid=multibody.preset_fluid(P))
    assert bool(res.ok) and float(jnp.max(res.torque_peak)) <= P.torque_limit
    assert float(res.speed) == pytest.approx(cmap.speed[i, j], rel=1e-6)
    assert float(res.power) == pytest.approx(cmap.power[i, j], rel=1e-6)


MAIN_FIXED = r"""
int main(void) {
    diffgait_map_gen g; diffgait_map_real a[DIFFGAIT_MAP_N_JOINTS]; int n, q, c = -1;
    int cell = diffgait_map_lookup(%r, %r, &c);
    diffgait_map_init(&g, cell, %r, DIFFGAIT_MAP_TAU_S);
    printf("%%d %%d\n", cell, c);
    for (n = 0; n < 800; n++) {
        diffgait_map_step(&g, a);
        for (q = 0; q < DIFFGAIT_MAP_N_JOINTS; q++) printf("%%.12f ", a[q] * 57.29577951308232);
        printf("\n");
    }
    return 0;
}
"""


@pytest.mark.slow
def test_the_c_generator_plays_a_cells_drive_to_1e_4_deg(cmap, tmp_path):
    i, j = 1, 2
    command = MAIN_FIXED % (float(cmap.speeds[i]), float(cmap.heading_rates[j]), DT)
    out = _compile(tmp_path, commandmap.to_c_header(cmap), command)
    cell, clamped = (int(v) for v in out[0].split())
    assert (cell, clamped) == (i * 3 + j, 0)
    got = np.array([[float(v) for v in line.split()] for line in out[1:]])
    t = jnp.asarray(np.arange(800) * DT)
    want = np.degrees(np.asarray(chain.harmonic_drive(t, _harmonics(cmap, i, j), cmap.gait[i, j, 0])))
    assert got.shape == want.shape
    assert np.max(np.abs(got - want)) < 1e-4
    single = _compile(tmp_path, commandmap.to_c_header(cmap), command, "-DDIFFGAIT_MAP_REAL=float")  # an MCU's float
    err = np.max(np.abs(np.array([[float(v) for v in line.split()] for line in single[1:]]) - want))
    assert 1e-6 < err < 1e-2  # float's rounding, no worse


MAIN_SWITCH = r"""
int main(void) {
    diffgait_map_gen g; diffgait_map_real a[DIFFGAIT_MAP_N_JOINTS]; int n, q;
    diffgait_map_init(&g, %d, %r, %r);
    for (n = 0; n < 900; n++) {
        if (n == 300) printf("# %%d\n", diffgait_map_command(&g, %r, %r));
        diffgait_map_step(&g, a);
        for (q = 0; q < DIFFGAIT_MAP_N_JOINTS; q++) printf("%%.15e ", a[q]);
        printf("\n");
    }
    return 0;
}
"""


def _weighted(cmap, i, j):
    """The generator's state for a cell: f, then f mean, f A cos(phi), f A sin(phi)."""
    f, a, p = cmap.gait[i, j, 0], cmap.amplitude[i, j], cmap.phase[i, j]
    return np.concatenate([[f], f * cmap.mean[i, j], (f * a * np.cos(p)).ravel(), (f * a * np.sin(p)).ravel()])


def _replay(cmap, start, end, tau):
    """The generator's recurrences in numpy: angles each tick, the command at tick 300."""
    J, H = cmap.amplitude.shape[-2:]
    now, target = _weighted(cmap, *start), _weighted(cmap, *start)
    alpha = 1.0 - np.exp(-DT / tau) if tau > 0 else 1.0
    psi, out = 0.0, []
    k = np.arange(1, H + 1)
    for n in range(900):
        if n == 300:
            target = _weighted(cmap, *end)
        fm, fa, fb = now[1:1 + J], now[1 + J:1 + J + J * H].reshape(J, H), now[1 + J + J * H:].reshape(J, H)
        out.append((fm + np.sum(fa * np.sin(k * psi) + fb * np.cos(k * psi), axis=1)) / now[0])
        psi += 2 * np.pi * now[0] * DT
        if psi >= 2 * np.pi:
            psi -= 2 * np.pi * np.floor(psi / (2 * np.pi))
        now = now + alpha * (target - now)
    return np.array(out)


def _own_peak_rate(cmap, i, j):
    f = cmap.gait[i, j, 0]
    t = np.arange(2048) / (2048 * f)
    k = np.arange(1, cmap.amplitude.shape[-1] + 1)
    return np.max(np.abs(np.sum(cmap.amplitude[i, j][None] * 2 * np.pi * f * k * np.cos(
        2 * np.pi * f * t[:, None, None] * k + cmap.phase[i, j][None]), axis=-1)))


@pytest.mark.slow
def test_a_command_change_blends_with_no_jump_in_angle(cmap, tmp_path):
    """From a right turn at one speed to a left turn at another: the C generator's angles are the
    numpy replay's; no tick moves a joint faster than ``blend_peak_rate`` says a blend can, and a
    slow blend no faster than the faster gait's own rate (its convexity); switching at once jumps."""
    start, end = (1, 0), (2, 2) if cmap.reachable[2, 2] else (1, 2)
    assert cmap.reachable[start] and cmap.reachable[end] and cmap.choice[start] != cmap.choice[end]
    header = commandmap.to_c_header(cmap)
    u, r = float(cmap.speeds[end[0]]), float(cmap.heading_rates[end[1]])
    steps = {}
    for tau in (0.5, 0.0):
        out = _compile(tmp_path, header, MAIN_SWITCH % (int(start[0] * 3 + start[1]), DT, tau, u, r))
        assert out[300] == "# 0"  # a command inside the map: not clamped
        got = np.array([[float(v) for v in line.split()] for line in out[:300] + out[301:]])
        np.testing.assert_allclose(got, _replay(cmap, start, end, tau), atol=1e-9)
        assert np.all(np.abs(got) <= cmap.limits)  # convex in the two gaits' angles
        steps[tau] = np.max(np.abs(np.diff(got, axis=0)))
    peak = commandmap.blend_peak_rate(cmap, 0.5)[0]
    assert steps[0.5] <= 1.02 * peak * DT
    assert steps[0.0] > 10 * peak * DT  # an instant switch jumps: the bound means something
    own = max(_own_peak_rate(cmap, i, j) for i, j in zip(*np.nonzero(cmap.reachable)))
    assert commandmap.blend_peak_rate(cmap, 1e9)[0] <= own * (1 + 1e-9) <= P.speed_limit
    tau = commandmap.blend_time(cmap)
    assert commandmap.blend_peak_rate(cmap, tau)[0] <= P.speed_limit


MAIN_LOOKUP = r"""
int main(void) {
    static const double cmd[][2] = {%s};
    unsigned k;
    for (k = 0; k < sizeof cmd / sizeof cmd[0]; k++) {
        int c = -1, cell = diffgait_map_lookup(cmd[k][0], cmd[k][1], &c);
        printf("%%d %%d\n", cell, c);
    }
    return 0;
}
"""


@pytest.mark.slow
def test_a_command_outside_the_map_is_clamped_and_flagged_in_c_as_in_python(cmap, tmp_path):
    (tu, tr), s, h = cmap.tolerance, cmap.speeds, cmap.heading_rates
    commands = [(s[1], h[1]), (s[0] + 0.9 * tu, h[2] - 0.9 * tr), (s[-1] + 5 * tu, 0.0), (-1.0, h[0] - 3 * tr),
                (s[1] + 0.4 * tu, h[0] + 1.1 * tr), (s[2], h[0]), (s[2], 1e3)]
    out = _compile(tmp_path, commandmap.to_c_header(cmap),
                   MAIN_LOOKUP % ", ".join(f"{{{float(u)!r}, {float(r)!r}}}" for u, r in commands))
    for (u, r), line in zip(commands, out):
        hit = commandmap.lookup(cmap, u, r)
        assert [int(v) for v in line.split()] == [hit.index[0] * 3 + hit.index[1], int(hit.clamped)], (u, r)
    assert not commandmap.lookup(cmap, s[1], h[1]).clamped
    far = commandmap.lookup(cmap, s[-1] + 5 * tu, 0.0)
    assert far.clamped and far.index == (2, 1) and "outside the map" in far.message
    i, j = np.argwhere(~cmap.reachable)[0]
    gap = commandmap.lookup(cmap, s[i], h[j])
    a, b = cmap.plays[i, j]
    assert gap.clamped and gap.index == (i, j)
    assert f"not reachable within the servo limits: clamped to cell ({a}, {b})" in gap.message
    with pytest.raises(ValueError, match="finite"):
        commandmap.lookup(cmap, float("nan"), 0.0)


HOSTILE = ["j*/1 int x; /*", 'j"2\\', "\U0001F41F??/", "a\nint x;\n#error injected"]

MAIN_NAMES = r"""
int main(void) {
    int j; const unsigned char *p;
    for (j = 0; j < DIFFGAIT_MAP_N_JOINTS; j++) {
        for (p = (const unsigned char *)diffgait_map_joint_names[j]; *p; p++) printf("%02x", *p);
        printf("\n");
    }
    for (p = (const unsigned char *)diffgait_map_robot; *p; p++) printf("%02x", *p);
    printf("\n");
    return 0;
}
"""


@pytest.mark.slow
def test_a_header_with_hostile_names_compiles_and_holds_them_byte_for_byte(cmap, tmp_path):
    import dataclasses

    odd = dataclasses.replace(cmap, robot="fish */ int x; /*\n#error x", joints=tuple(HOSTILE), source="a*/b??/.toml")
    out = _compile(tmp_path, commandmap.to_c_header(odd), MAIN_NAMES)
    assert out == [n.encode("utf-8").hex() for n in HOSTILE + [odd.robot]]


K8 = robots.resolve("knifefish8", None)
FIN_TABLE = commandmap.candidate_table(K8, frequencies=(0.5, 1.0), scales=(1.0,), m_levels=(0.5, 1.0, 2.0),
                                       bias_deg=(-10.0, 0.0, 10.0))
"""18 candidates of knifefish8 in its free-swimming hull (tests/test_follow.py follows a route with them)."""


@pytest.fixture(scope="module")
def fin_ev():
    return commandmap.evaluate(K8, FIN_TABLE)


def _synthetic_fin(multiplier):
    """Six knifefish8 candidates with made-up predictions (no hull solved): two speeds, three
    turns, the least power where ``multiplier`` is above 1."""
    K = 12
    speed = np.repeat([0.05, 0.1], 6)
    rate = np.tile([-0.1, -0.1, 0.0, 0.0, 0.1, 0.1], 2)
    power = np.tile([1.0, 2.0], 6)  # the first of each pair the cheaper
    J, H = 8, 3
    return commandmap.Evaluated(
        table=np.tile([1.0, 1.0, 1.0, 0.0], (K, 1)), speed=speed, heading_rate=rate, power=power,
        margin=np.full(K, 0.5), ok=np.ones(K, bool), mean=np.zeros((K, J)), amplitude=np.zeros((K, J, H)),
        phase=np.zeros((K, J, H)), rate_margin=np.full(K, 0.5), multiplier=np.asarray(multiplier, float))


def test_a_stable_map_keeps_the_stable_gaits_alone():
    """``stable``: every cell holds a gait whose periodic state is stable (multiplier below 1),
    where the least-power choice would take the unstable one; the note says how many were left
    out; none stable, or a serial robot (no multiplier), is one clear error."""
    mult = np.tile([1.3, 0.9], 6)  # the cheaper of each pair unstable
    ev = _synthetic_fin(mult)
    every = commandmap.command_map(K8, 2, 3, evaluated=ev)
    stable = commandmap.command_map(K8, 2, 3, evaluated=ev, stable=True)
    assert np.all(every.multiplier > 1) and np.all(every.reachable)  # least power: the unstable ones
    assert np.all(stable.multiplier < 1) and np.all(stable.reachable)
    np.testing.assert_array_equal(stable.heading_rate, every.heading_rate)
    assert "6 kept, 6 within the limits left out" in stable.note and stable.kept == 6
    assert commandmap.stable_turns(ev) and not commandmap.stable_turns(_synthetic_fin(np.where(
        np.tile([-0.1, -0.1, 0.0, 0.0, 0.1, 0.1], 2) > 0, 1.2, 0.9)))  # no stable left turn
    with pytest.raises(ValueError, match="none of the 12 gait.s. of knifefish8 within the servo limits swims a stable"):
        commandmap.command_map(K8, 2, 3, evaluated=_synthetic_fin(np.full(12, 1.1)), stable=True)
    with pytest.raises(ValueError, match="'carangiform4' is a serial robot, whose model reports no Floquet"):
        commandmap.command_map(P, 2, 3, stable=True)


def test_the_command_refuses_stable_on_a_serial_robot_in_one_line(tmp_path, capsys):
    from diffgait.cli import main

    out = tmp_path / "map.json"
    assert main(["command-map", "--preset", "carangiform4", "--stable", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--stable keeps a fin robot's gaits" in err and not out.exists()


@pytest.mark.slow
def test_a_fin_robots_map_turns_both_ways_and_its_mirror_pairs_mirror(fin_ev):
    """The hull's heading rate (``finbody.swim_gait``, or ``finbody.as_swum`` where the periodic
    state is unstable) fills columns left and right; the mirror
    (m, b) <-> (1/m, -b) swims the same speed at the opposite heading rate (finbody's mirror
    symmetry, to 1e-9); each cell's prediction is its candidate's; a gait whose solve is not
    ``ok`` is not kept; the multiplier is the hull's (knifefish8's straight swimming stable, its keel)."""
    ev = fin_ev
    f, m, b = FIN_TABLE[:, 0], FIN_TABLE[:, 2], FIN_TABLE[:, 3]
    for k in range(len(FIN_TABLE)):
        (twin,) = np.flatnonzero((f == f[k]) & np.isclose(m, 1 / m[k]) & np.isclose(b, -b[k]))
        assert ev.ok[k] == ev.ok[twin]
        assert ev.speed[twin] == pytest.approx(ev.speed[k], rel=1e-9)
        assert ev.heading_rate[twin] == pytest.approx(-ev.heading_rate[k], rel=1e-9, abs=1e-12)
        assert ev.power[twin] == pytest.approx(ev.power[k], rel=1e-9)
    straight = (m == 1) & (b == 0)
    assert np.all(np.abs(ev.heading_rate[straight]) < 1e-12) and np.all(ev.multiplier[straight] < 1)
    assert not np.any(ev.kept & ~ev.ok)  # a combination that does not converge is left out
    fin = commandmap.command_map(K8, 3, 3, evaluated=ev)
    unstable = bool(np.any(ev.kept & (ev.multiplier > 1)))
    assert fin.model == "fin" and fin.shape == (3, 3) and ("unstable periodic state" in fin.note) == unstable
    from diffgait import finbody  # an unstable gait is mapped as swum from rest, a stable one by its periodic state

    for k in np.flatnonzero(ev.ok & (m != 1))[:2]:
        g = commandmap._gait(K8, commandmap._base(K8), jnp.asarray(FIN_TABLE[k]))
        want = finbody.as_swum(K8, g) if ev.multiplier[k] > 1 else finbody.swim_gait(K8, g)
        assert ev.heading_rate[k] == pytest.approx(float(want.heading_rate), rel=1e-9, abs=1e-12)
        assert ev.speed[k] == pytest.approx(float(want.speed), rel=1e-9)
    assert fin.heading_rates[0] < 0 == fin.heading_rates[1] < fin.heading_rates[2]
    assert fin.heading_rates[2] == pytest.approx(np.max(np.abs(ev.heading_rate[ev.kept])))
    for j, side in ((0, -1), (2, 1)):  # right and left columns, each reached
        assert fin.reachable[:, j].any() and np.all(np.sign(fin.heading_rate[fin.reachable[:, j], j]) == side)
    np.testing.assert_array_equal(fin.reachable, fin.reachable[:, ::-1])
    c = fin.choice
    assert np.all(ev.kept[c])
    for name in ("speed", "heading_rate", "power", "multiplier"):
        np.testing.assert_array_equal(getattr(fin, name), getattr(ev, name)[c], err_msg=name)
    doc = json.loads(json.dumps(commandmap.to_json(fin)))
    assert doc["cells"][2]["floquet_multiplier"] == pytest.approx(fin.multiplier[0, 2])


@pytest.mark.slow
def test_a_fin_maps_header_plays_the_rays_table_with_its_bias(fin_ev, tmp_path):
    """The C generator of a fin robot's map plays a cell's ray angles to 1e-4 deg of
    ``gaits.ray_angles`` (the robot's own ray table, no harmonics in it) plus the cell's bias."""
    import dataclasses

    ev = fin_ev
    k = int(np.flatnonzero(ev.kept & (FIN_TABLE[:, 3] != 0) & (FIN_TABLE[:, 2] != 1))[0])
    one = commandmap.command_map(K8, 1, 1, evaluated=dataclasses.replace(
        ev, ok=np.arange(len(FIN_TABLE)) == k))  # a map of that one gait
    assert one.choice[0, 0] == k
    out = _compile(tmp_path, commandmap.to_c_header(one), MAIN_FIXED % (float(one.speeds[0]), 0.0, DT))
    assert out[0].split() == ["0", "0"]
    got = np.array([[float(v) for v in line.split()] for line in out[1:]])
    row = FIN_TABLE[k]
    g = dataclasses.replace(commandmap._gait(K8, commandmap._base(K8), jnp.asarray(row)), bias=None)
    want = np.degrees(np.asarray(gaits.ray_angles(jnp.asarray(np.arange(800) * DT), K8.rays(), g, "paper")) + row[3])
    assert abs(row[3]) > 0.1 and np.max(np.abs(got - want)) < 1e-4


@pytest.mark.slow
def test_the_command_writes_standard_json_and_says_a_clamped_query_once(tmp_path, capsys, monkeypatch, cmap):
    for name, value in LEVELS.items():  # the tiny family above (its program is compiled already)
        const = {"scales": "SCALES", "m_levels": "M_LEVELS", "bias_deg": "BIAS_LEVELS_DEG"}[name]
        monkeypatch.setattr(commandmap, const, value)
    out = tmp_path / "map.json"
    code, stdout, err = run(capsys, "command-map", "--preset", "carangiform4", "--speeds", "3", "--turn-rates", "3",
                            "--frequencies", "3", "--out", str(out), "--json", "--query", "9,0")
    assert code == 0, err
    assert err.count("outside the map") == 1 and "clamped" in err
    doc = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"non-standard JSON {c}"))
    assert doc["robot"] == "carangiform4" and doc["speeds_m_s"] == pytest.approx(cmap.speeds.tolist())
    assert doc["heading_rates_rad_s"] == pytest.approx(cmap.heading_rates.tolist())
    assert doc["reachable"] == cmap.reachable.tolist() and len(doc["cells"]) == 9
    c = doc["cells"][5]
    assert (c["frequency_hz"], c["power_w"], c["bias_deg"]) == pytest.approx(
        (cmap.gait[1, 2, 0], cmap.power[1, 2], np.degrees(cmap.gait[1, 2, 3])))
    query = json.loads(stdout)["query"]
    assert query == {"speed_m_s": 9.0, "heading_rate_rad_s": 0.0, "speed_index": 2, "turn_index": 1, "clamped": True,
                     "message": query["message"]} and "outside the map" in query["message"]


@pytest.mark.slow
def test_a_map_of_gaits_that_do_not_turn_or_swim_one_speed_is_refused_more_points_than_that():
    """Symmetric gaits alone (m = 1, no bias) turn by round-off: several heading-rate columns
    would rank it. (The tiny family's rows repeated: its compiled program.)"""
    straight = TABLE[(TABLE[:, 2] == 1.0) & (TABLE[:, 3] == 0.0)]
    tiled = np.resize(straight, TABLE.shape)
    with pytest.raises(ValueError, match=r"--turn-rates 3: .* \(round-off: none turns\); use --turn-rates 1"):
        commandmap.command_map(P, 3, 3, table=tiled)
    one = commandmap.command_map(P, 3, 1, table=tiled)
    assert one.heading_rates.tolist() == [0.0] and one.reachable[[0, -1], 0].all()
    with pytest.raises(ValueError, match="all swim one speed; use --speeds 1"):
        commandmap.command_map(P, 3, 1, table=np.resize(straight[3], TABLE.shape))


@pytest.mark.parametrize("argv, message", [
    (["--speeds", "0", "--out", "m.json"], "--speeds 0 must be a whole number from 1 to 64"),
    (["--turn-rates", "65", "--out", "m.h"], "--turn-rates 65"),
    (["--out", "map.txt"], "--out map.txt: the suffix '.txt' is not .json"),
    (["--out", "m.h", "--query", "fast,left"], "--query 'fast,left' must be SPEED_M_S,TURN_RAD_S"),
])
def test_bad_options_are_one_line_and_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "command-map", "--preset", "carangiform4", *argv)
    one_line(code, err, message)
    assert not list(tmp_path.iterdir())  # refused before any work
