"""Closed loop in simulation (``diffgait.follow``): the guidance law on a kinematic unicycle
against its closed-form decay, the generator against the header's recurrences replayed in
numpy, a route followed in the multibody model (and its mirror), a fin robot's hull following a
short route (and its mirror) in both engines, MuJoCo's closed loop, and bad input."""

import dataclasses
import json
import math

import numpy as np
import pytest

from diffgait import commandmap, follow, robots
from diffgait.cli import main

P = robots.resolve("carangiform4", None)


def _toy_map(rates=(-0.1, 0.0, 0.1)):
    """A 2 x 3 command map of carangiform4 built by hand: a 2 Hz travelling wave (one harmonic
    per joint of three), the turn columns a mean bend of the joints (no model in it)."""
    J, H = 4, 3
    N, M = 2, len(rates)
    amp = np.zeros((N, M, J, H))
    amp[..., 0] = np.array([0.1, 0.15, 0.2, 0.25])
    for i in range(N):
        amp[i] *= 0.7 + 0.3 * i
    phase = np.zeros((N, M, J, H))
    phase[..., 0] = -np.arange(J) * 0.8
    mean = np.zeros((N, M, J))
    for j, r in enumerate(rates):
        mean[:, j] = -0.5 * r  # a positive bend turns clockwise (commandmap's doc)
    gait = np.zeros((N, M, 4))
    gait[..., 0] = np.array([1.5, 2.0])[:, None]
    gait[..., 1] = 1.0
    gait[..., 2] = 1.0
    speeds = np.array([0.1, 0.2])
    return commandmap.CommandMap(
        robot=P.name, source=P.source, model="multibody", joints=("j1", "j2", "j3", "j4"),
        limits=np.full(J, 1.0), speed_limit=float(P.speed_limit), wavelength=float(P.wavelength), backward=False,
        speeds=speeds, heading_rates=np.asarray(rates, float), tolerance=(0.05, 0.05), reachable=np.ones((N, M), bool),
        plays=np.stack(np.meshgrid(np.arange(N), np.arange(M), indexing="ij"), -1), choice=np.zeros((N, M), int),
        gait=gait, power=np.ones((N, M)), speed=np.broadcast_to(speeds[:, None], (N, M)).copy(),
        heading_rate=np.broadcast_to(np.asarray(rates, float), (N, M)).copy(), margin=np.full((N, M), 0.5),
        mean=mean, amplitude=amp, phase=phase, speed_range=np.tile([0.1, 0.2], (M, 1)), candidates=N * M, kept=N * M)


def test_los_is_the_closed_form_geometry():
    chi, e, along, length = follow.los([0.0, 0.0], [2.0, 0.0], [0.5, 0.3], 0.6)
    assert length == pytest.approx(2.0) and along == pytest.approx(0.5) and e == pytest.approx(0.3)
    assert chi == pytest.approx(math.atan(-0.3 / 0.6))  # left of the leg: steer right, back onto it
    chi, e, _, _ = follow.los([1.0, 1.0], [1.0, 3.0], [1.2, 2.0], 0.4)  # a leg toward +y, the point to its right
    assert e == pytest.approx(-0.2) and chi == pytest.approx(math.pi / 2 + math.atan(0.2 / 0.4))
    # behind the leg's start: toward the point a lookahead into the leg, (0.6, 0), not the line's
    chi, e, along, _ = follow.los([0.0, 0.0], [2.0, 0.0], [-3.0, 0.5], 0.6)
    assert along == pytest.approx(-3.0) and e == pytest.approx(0.5) and chi == pytest.approx(math.atan2(-0.5, 3.6))
    chi0, _, _, _ = follow.los([0.0, 0.0], [2.0, 0.0], [0.0, 0.5], 0.6)  # continuous at the start
    assert chi0 == pytest.approx(math.atan(-0.5 / 0.6))


def test_the_guidance_brings_a_unicycle_onto_the_leg_at_the_rate_los_predicts():
    """With the heading following the command closely (a high gain, no lag) the cross-track error
    of a unicycle obeys de/dt = -U sin(atan(e / Delta)): e decays as exp(-U t / Delta) while small."""
    U, delta, e0 = 0.2, 0.5, 0.02
    gains = follow.Gains(delta, kp=40.0, ki=0.0)
    points = np.array([[0.0, e0], [20.0, e0]])  # the leg runs e0 to the left of the start
    t, xy, _, _ = follow.unicycle(points, np.array([0.1]), gains, U, 4.0, dt=0.002)
    e = xy[:, 1] - e0
    sel = (t > 0.5) & (t < 3.5)
    rate = -np.polyfit(t[sel], np.log(-e[sel]), 1)[0]
    assert rate == pytest.approx(U / delta, rel=0.03)


def test_the_guidance_takes_a_lagging_unicycle_through_every_waypoint_and_its_mirror_the_mirror_way():
    L = 0.4
    points = np.array([[0, 0], [3 * L, 0], [3 * L, 2 * L], [0, 2 * L]])
    radii = np.full(3, 0.5 * L)
    gains = follow.Gains(1.5 * L, rate_limit=1.0)
    t, xy, hd, reached = follow.unicycle(points, radii, gains, 0.25, 40.0, lag=0.7)
    assert np.all(np.isfinite(reached)) and np.all(np.diff(reached) > 0)
    d = np.hypot(xy[:, None, 0] - points[None, 1:, 0], xy[:, None, 1] - points[None, 1:, 1])
    assert np.all(d.min(axis=0) < radii)
    mirror = points * [1, -1]
    _, xy_m, hd_m, reached_m = follow.unicycle(mirror, radii, gains, 0.25, 40.0, lag=0.7)
    np.testing.assert_allclose(xy_m, xy * [1, -1], atol=1e-9)
    np.testing.assert_allclose(reached_m, reached)
    assert follow.cross_track(points, xy[t < reached[0]]).max() < 0.02 * L  # the first leg is straight ahead


def test_a_waypoint_inside_the_turning_circle_is_orbited_unless_the_course_is_held_out_of_it():
    """A unicycle turning at most 0.2 rad/s at 0.2 m/s turns on a 1 m circle. A waypoint 0.8 m
    to its left lies inside it: chased directly, the unicycle circles it for ever (the closest
    approach is the geometry's, |(0, 0.8) - (0, 1)| + ... > the radius); with the rule
    (``Gains.turning_radius``) it holds its course until the point is outside the circle, then
    turns onto it and reaches it; the mirrored point, the mirrored path."""
    U, rmax = 0.2, 0.2
    R = U / rmax
    points = np.array([[0.0, 0.0], [0.0, 0.8]])
    radii = np.array([0.1])
    chase = follow.Gains(0.3, kp=4.0, ki=0.0, rate_limit=rmax, turning_radius=0.0)
    t, xy, _, reached = follow.unicycle(points, radii, chase, U, 120.0, dt=0.01)
    assert np.isnan(reached[0])
    d = np.hypot(*(xy - points[1]).T)
    assert d[t > 40].min() > 0.15  # it settles on a circle about the point, never reaching it
    held = dataclasses.replace(chase, turning_radius=R)
    t, xy, _, reached = follow.unicycle(points, radii, held, U, 120.0, dt=0.01)
    assert np.isfinite(reached[0]) and reached[0] < 60
    before = t < 4.0  # (the point leaves the circle, less half its radius, at x = 0.93 m: 4.6 s)
    assert np.max(np.abs(xy[before, 1])) < 1e-9  # straight on at first (the point inside the left circle)
    _, xy_m, _, reached_m = follow.unicycle(points * [1, -1], radii, held, U, 120.0, dt=0.01)
    np.testing.assert_allclose(xy_m, xy * [1, -1], atol=1e-9)
    assert reached_m[0] == reached[0]
    # (left, right) radii: the side asked is the one that counts
    assert np.isfinite(follow.unicycle(points, radii, dataclasses.replace(chase, turning_radius=(R, 0.0)), U, 120.0,
                                       dt=0.01)[3][0])


def _in_order(t, xy, points, radii):
    """The times (s) a path ``xy`` (S, 2) at ``t`` first comes within each waypoint's radius,
    each after the one before (nan: never, and the next counted from the last reached)."""
    after, out = 0.0, []
    for w in range(len(points) - 1):
        hit = np.flatnonzero((np.hypot(*(xy - points[w + 1]).T) <= radii[w]) & (t >= after))
        out.append(t[hit[0]] if hit.size else np.nan)
        after = out[-1] if hit.size else after
    return np.array(out)


def test_a_square_tighter_than_the_turning_circle_is_passed_corner_by_corner_when_chased():
    """A slow unicycle (0.043 m/s, a turning circle of 3.7 body lengths of 0.28 m, a 10 s lag,
    the slow gains) on a square of 4 body lengths: chased (the default), it passes every corner in
    order within half a body length; giving up a waypoint overshot along its leg
    (``Gains.give_up``) misses the third corner."""
    L, U, R = 0.28, 0.043, 3.7 * 0.28
    points = np.array([[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]) * L
    radii = np.full(4, 0.5 * L)

    def in_order(give_up):
        g = follow.Gains(1.5 * L, kp=0.19, ki=0.0, rate_limit=U / R, turning_radius=R, lead=10.0, give_up=give_up)
        t, xy, _, _ = follow.unicycle(points, radii, g, U, 1500.0, dt=0.5, lag=10.0)
        return _in_order(t, xy, points, radii)

    chased = in_order(False)
    assert np.all(np.isfinite(chased)) and np.all(np.diff(chased) > 0)
    assert np.isnan(in_order(True)[2])


@pytest.mark.parametrize("estimate", [0.8, 1.0, 1.25])
def test_a_square_a_quarter_of_the_turning_circle_is_passed_in_an_hour(estimate):
    """MuJoCo's knifefish8 as a unicycle: 0.043 m/s on a circle of 17.7 body lengths, a 10 s
    lag, the square of 4 body lengths, the turning circle known to within -20 % and +25 %: every
    corner passed in order within half a body length in an hour, a loop round to each (before
    the segment's line of sight, a robot behind a leg's start followed the leg's line away from
    it, and the third corner took 2000 s)."""
    L, U, R = 0.28, 0.043, 17.7 * 0.28
    points = np.array([[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]) * L
    radii = np.full(4, 0.5 * L)
    g = follow.Gains(1.5 * L, kp=0.19, ki=0.0, rate_limit=U / R, turning_radius=estimate * R, lead=10.0)
    t, xy, _, _ = follow.unicycle(points, radii, g, U, 3600.0, dt=0.5, lag=10.0)
    reached = _in_order(t, xy, points, radii)
    assert np.all(np.isfinite(reached))
    assert np.all(np.diff(reached) < 1000)  # a loop round (2 pi R / U = 720 s) and a leg to each


def test_the_generator_is_the_headers_recurrences_as_the_tick_shrinks():
    cm = _toy_map()
    a, b = follow.cell_drive(cm, 0, 0)._replace(psi=0.7), follow.cell_drive(cm, 1, 2)
    tau, T = 0.4, 1.2
    t_fine = np.linspace(0, T, 4001)
    th, th1, th2, state = follow.generator(t_fine, a, b, tau)
    h = t_fine[1] - t_fine[0]
    np.testing.assert_allclose(np.gradient(th, h, axis=0)[2:-2], th1[2:-2], atol=2e-5 * np.abs(th1).max())
    np.testing.assert_allclose(np.gradient(th1, h, axis=0)[2:-2], th2[2:-2], atol=2e-4 * np.abs(th2).max())
    errs = []
    for dt in (1e-3, 5e-4):  # the header's tick, replayed in numpy (tests/test_commandmap.py's _replay)
        now = np.concatenate([[a.f], a.wm, a.wa.ravel(), a.wb.ravel()])
        tg = np.concatenate([[b.f], b.wm, b.wa.ravel(), b.wb.ravel()])
        J, H = a.wa.shape
        k = np.arange(1, H + 1)
        psi, out, alpha = a.psi, [], 1 - math.exp(-dt / tau)
        n = int(round(T / dt))
        for _ in range(n + 1):
            fm, fa, fb = now[1:1 + J], now[1 + J:1 + J + J * H].reshape(J, H), now[1 + J + J * H:].reshape(J, H)
            out.append((fm + np.sum(fa * np.sin(k * psi) + fb * np.cos(k * psi), axis=1)) / now[0])
            psi += 2 * np.pi * now[0] * dt
            now = now + alpha * (tg - now)
        cont = follow.generator(dt * np.arange(n + 1), a, b, tau)[0]
        errs.append(np.abs(np.array(out) - cont).max())
    assert errs[0] < 2e-3 and errs[1] == pytest.approx(errs[0] / 2, rel=0.1)  # first order in the tick
    assert state.f[-1] == pytest.approx(b.f + (a.f - b.f) * math.exp(-T / tau))


class _FirstOrder:
    """A fake engine for ``yaw_lag``: each beat the heading rate moves ``1 - a`` of the way to the
    cell's (the toy map's mean bend, ``-0.5 r``, read back from the drive), a first-order response."""

    def __init__(self, a):
        self.a, self.r, self.h = a, 0.0, 0.0

    def beat(self, period, now, target, tau):
        self.r = self.a * self.r + (1 - self.a) * (-2.0 * float(target.wm[0]) / float(target.f))
        t = np.linspace(0.0, period, 5)
        heading = self.h + self.r * t
        self.h = float(heading[-1])
        return t, np.zeros((5, 2)), heading, None, target._replace(psi=0.0)


@pytest.mark.parametrize("a", [0.5, 0.8, 0.95])
def test_the_yaw_lag_is_a_first_order_response_s_time_constant(a):
    """On a first-order response (rate ``r_k = r (1 - a^k)`` after k beats of the turn), the lag
    is the first whole beat at 63 % of the final rate (the mean of the last five of
    ``LAG_BEATS[1]``; ``ceil(ln 0.37 / ln a)`` beats once the response has settled by then) of
    the turning cell (the toy map's 2 Hz row at 0.2 m/s), the same to either side."""
    lag, period = follow.yaw_lag(P, _toy_map(), 0.2, 0.5, engine=lambda: _FirstOrder(a))
    assert period == pytest.approx(0.5)
    n = follow.LAG_BEATS[1]
    final = np.mean(1 - a ** np.arange(n - 4, n + 1))
    beats = math.ceil(math.log(1 - 0.63 * final) / math.log(a))
    assert lag == pytest.approx(beats * 0.5)
    if a <= 0.8:
        assert beats == math.ceil(math.log(0.37) / math.log(a))
    still = follow.yaw_lag(P, _toy_map(), 0.2, 0.5, engine=lambda: _FirstOrder(1.0))  # never turns
    assert still == (0.0, 0.5)


class _Unicycle:
    """A fake engine for ``follow_route``: a unicycle swimming each beat at the cell's speed (the
    toy map's, by its frequency: 1.5 Hz 0.1 m/s, 2 Hz 0.2 m/s) and turning at its rate (the mean
    bend read back, ``-0.5 r``), reached through a first-order lag of half a beat; the cell of
    speed row 0 turning to ``side`` (+1 left, -1 right, 0 neither) turns a tenth of what the map
    says, and every cell swims ``slow`` times the map's speed."""

    def __init__(self, side=0, slow=1.0):
        self.side, self.slow, self.r, self.h, self.xy = side, slow, 0.0, 0.0, np.zeros(2)

    def beat(self, period, now, target, tau):
        row = int(float(target.f) > 1.75)  # 1.5 Hz: row 0, 2 Hz: row 1
        r = -2.0 * float(target.wm[0]) / float(target.f)
        if row == 0 and self.side * r > 0:
            r *= 0.1
        u = 0.1 * (1 + row) * self.slow
        t = np.linspace(0.0, period, 9)
        rate = r + (self.r - r) * np.exp(-t / (0.5 * period))
        heading = self.h + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
        xy = self.xy + np.concatenate([[np.zeros(2)], np.cumsum(
            u * np.diff(t)[:, None] * np.stack([np.cos(heading[1:]), np.sin(heading[1:])], -1), axis=0)])
        self.r, self.h, self.xy = float(rate[-1]), float(heading[-1]), xy[-1]
        return t, xy, heading, None, target._replace(psi=0.0)


@pytest.mark.parametrize("side", [1, -1])
def test_a_cell_that_does_not_turn_as_the_map_says_gives_the_sharpest_turn_up(side):
    """A map whose tightest left circle (cell (0, 2), 1 m at its word) turns a tenth of that on
    the engine (``_Unicycle``): learned cell by cell, the sharpest turn moves to (1, 2), the
    cell that turns (2 m), which plays the rest of the route's sharp turns; both waypoints are
    reached. The right turn with the liar (0, 0) the mirror way."""
    cm = _toy_map()
    route = follow.route_from_dict({"robot": "carangiform4", "waypoint": [
        {"x_mm": 3000, "y_mm": 0}, {"x_mm": 3000, "y_mm": side * 4000}]})
    run = follow.follow_route(route, cm, lambda: _Unicycle(side), seconds=300.0)
    assert run.engine == "own" and np.all(np.isfinite(run.reached)) and np.all(run.miss < run.radii)
    turn = 1 + side
    sharp = [tuple(c) for c, (_, r) in zip(run.cells.tolist(), run.commands) if side * r >= 0.1]
    assert (0, turn) in sharp and sharp[-1] == (1, turn)
    last = max(k for k, c in enumerate(sharp) if c == (0, turn))
    assert all(c == (1, turn) for c in sharp[last + 1:]) and len(sharp) - last > 5


def test_the_default_time_grows_for_an_engine_slower_than_the_map():
    """An engine swimming a fiftieth of the map's speed: the map's default time (the route ten
    times over at the cruise speed, and two turning circles) ends before the waypoint 3 m ahead; the
    default, raised on the speed as swum, reaches it, with news every ``NEWS_S`` s simulated."""
    cm = _toy_map()
    route = follow.route_from_dict({"robot": "carangiform4", "waypoint": [{"x_mm": 3000, "y_mm": 0}]})
    # the map's: its widest turning circle 0.2 m/s over 0.1 rad/s, its middle speed 0.2 m/s
    first = follow._default_seconds(np.array([[0.0, 0.0], [3.0, 0.0]]), 2.0, 0.2)
    assert first == pytest.approx((30 + 2 * 2 * math.pi * 2) / 0.2 + 10)
    short = follow.follow_route(route, cm, lambda: _Unicycle(slow=0.02), seconds=first)
    assert np.isnan(short.reached[0]) and short.beat_times[-1] == pytest.approx(first)
    news = []
    run = follow.follow_route(route, cm, lambda: _Unicycle(slow=0.02), progress=lambda *a: news.append(a))
    assert np.isfinite(run.reached[0]) and run.reached[0] > first
    # the run's news: every NEWS_S s simulated, then the waypoint passed, the time raised past the map's
    assert [k for k, _, _, _ in news] == [0] * len(news) and [p for *_, p in news] == [False] * (len(news) - 1) + [True]
    times = np.array([t for _, t, _, _ in news])
    assert len(news) == 1 + int(times[-1] // follow.NEWS_S) and np.all(np.diff(times[:-1] // follow.NEWS_S) == 1)
    assert news[-1][2] > first


def test_a_command_outside_the_map_is_clamped_with_its_reason():
    cm = _toy_map()
    (i, j), clamped, msg = follow.choose(cm, 0.15, 0.0)
    assert not clamped and msg == "" and j == 1
    (i, j), clamped, msg = follow.choose(cm, 0.15, 2.0)
    assert clamped and j == 2 and "heading rate 2 rad/s is outside the map" in msg
    (i, j), clamped, msg = follow.choose(cm, 5.0, 0.0)  # a cruise speed beyond the map: lowered to its reach
    assert i == 1 and not clamped


def _swum(cm):
    return cm.heading_rate.copy(), cm.speed.copy()


def test_the_sharpest_turn_moves_to_the_cell_that_turns_as_swum_and_its_mirror_the_mirror_way():
    """Cells learned one by one (module doc, 3): the sharpest left turn is the tightest circle of
    the fastest column, (0, 2) at the map's word; once (0, 2) is swum at a tenth of its rate, or
    turning the wrong way, the sharpest turn is (1, 2), the cell that turns; the mirrored map
    with the mirrored rates picks the mirrored cell to the right."""
    cm = _toy_map()
    rate, speed = _swum(cm)
    assert follow.choose_swum(cm, rate, speed, 0.15, 0.1, sharpest=True)[0] == (0, 2)
    for weak in (0.01, -0.05):
        rate[0, 2] = weak
        assert follow.choose_swum(cm, rate, speed, 0.15, 0.1, sharpest=True)[0] == (1, 2)
        mirror = follow.mirror_map(cm)
        cell, clamped, _ = follow.choose_swum(mirror, -rate[:, ::-1], speed[:, ::-1], 0.15, -0.1, sharpest=True)
        assert cell == (1, 0) and not clamped


def test_an_ask_beyond_the_rates_as_swum_is_the_sharpest_turn_and_said():
    """Every cell swum at a fifth of the map's rate: an ask within the map lies beyond them by more
    than a half column, so it plays the sharpest turn (the tightest circle of the
    fastest column) and is clamped with its reason; an ask within them is the column nearest."""
    cm = _toy_map()
    rate, speed = _swum(cm)
    rate *= 0.2
    rate[1, 2] = 0.05  # the fastest left turn as swum, and the tightest circle: 4 m against (0, 2)'s 5 m
    cell, clamped, msg = follow.choose_swum(cm, rate, speed, 0.1, 0.12)
    assert cell == (1, 2) and clamped and "beyond what the map's gaits turn as swum (-0.02 to 0.05 rad/s)" in msg
    cell, clamped, msg = follow.choose_swum(cm, rate, speed, 0.1, 0.02)
    assert cell == (0, 2) and not clamped and msg == ""  # the column nearest, at the cruise speed's row
    assert follow.choose_swum(cm, rate, speed, 0.1, 0.0)[0] == (0, 1)


def test_a_map_read_back_from_its_json_is_the_map():
    cm = _toy_map()
    back = follow.map_from_json(json.loads(json.dumps(commandmap.to_json(cm))), cm.speed_limit)
    for name in ("speeds", "heading_rates", "gait", "mean", "amplitude", "phase", "speed_range", "reachable", "plays"):
        np.testing.assert_allclose(getattr(back, name), getattr(cm, name), atol=1e-12, err_msg=name)
    assert back.tolerance == pytest.approx(cm.tolerance)


def _route_file(tmp_path, text, name="route.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize("text, message", [
    ('robot = "carangiform4"\n', "a route with one point"),
    ('robot = "carangiform4"\ncolour = 1\n[[waypoint]]\nx_mm = 100\ny_mm = 0\n', "unknown key 'colour'"),
    ('robot = "carangiform4"\n[[waypoint]]\nx_mm = 100\nz_mm = 0\ny_mm = 0\n', "waypoint 1: unknown key 'z_mm'"),
    ('robot = "carangiform4"\n[[waypoint]]\nx_mm = 0.5\ny_mm = 0\n', "within 1 mm of the point before it"),
    ('robot = "carangiform4"\n[[waypoint]]\nx_mm = 100\ny_mm = 0\nradius_mm = -1\n', "radius_mm = -1 must be > 0"),
    ('robot = "paper-serial"\n[[waypoint]]\nx_mm = 100\ny_mm = 0\n', "no free-swimming serial body"),
])
def test_bad_routes_are_one_line_and_exit_2(tmp_path, capsys, text, message):
    route = _route_file(tmp_path, text)
    assert main(["simulate", "--follow", str(route), "--engine", "multibody"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_a_command_clamped_is_said_once_per_run(tmp_path, capsys):
    """A route that needs a turn far sharper than the map's (0.1 rad/s): every beat's command is
    clamped, the count says so, the warning is one line."""
    (tmp_path / "map.json").write_text(json.dumps(commandmap.to_json(_toy_map())), encoding="utf-8")
    # (far enough to the left to lie outside the 2 m circle the map turns on: turned toward, not held off)
    route = _route_file(tmp_path, 'robot = "carangiform4"\n[[waypoint]]\nx_mm = 0\ny_mm = 8000\n')
    assert main(["simulate", "--follow", str(route), "--engine", "multibody", "--map", str(tmp_path / "map.json"),
                 "--seconds", "3", "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc["clamped"] >= 2 and doc["clamped"] == doc["beats"] - 1  # all but the first (straight) beat
    said = [line for line in err.splitlines() if "outside the map" in line]
    assert len(said) == 1 and f"{doc['clamped']} beat(s)" in said[0]
    assert doc["waypoints"][0]["reached_s"] is None and doc["waypoints"][0]["miss_mm"] > 500


def test_a_map_over_speed_alone_or_of_another_robot_is_refused():
    route = follow.route_from_dict({"robot": "carangiform4", "waypoint": [{"x_mm": 100.0, "y_mm": 0.0}]})
    with pytest.raises(ValueError, match=r"1 heading-rate column\(s\)\) is over speed only"):
        follow.follow_route(route, _toy_map(rates=(0.0,)), "multibody")
    fin_route = follow.route_from_dict({"robot": "knifefish8", "waypoint": [{"x_mm": 100.0, "y_mm": 0.0}]})
    with pytest.raises(ValueError, match="the command map is of robot 'carangiform4' \\(4 joints\\), the route's is "
                                         "'knifefish8' \\(8\\)"):
        follow.follow_route(fin_route, _toy_map(), "multibody")


# ----------------------------------------------------------------------------- a fin robot's hull

K8 = robots.resolve("knifefish8", None)
FIN_TABLE = commandmap.candidate_table(K8, frequencies=(0.5, 1.0), scales=(1.0,), m_levels=(0.5, 1.0, 2.0),
                                       bias_deg=(-10.0, 0.0, 10.0))
"""tests/test_commandmap.py's 18 candidates (one traced program for both)."""


@pytest.fixture(scope="module")
def fin_map():
    return commandmap.command_map(K8, 3, 3, table=FIN_TABLE)


@pytest.mark.slow
def test_knifefish8_reaches_a_waypoint_ahead_and_left_in_its_hull_and_the_mirror_route_the_mirror_way(fin_map):
    """One waypoint a body length ahead and 0.3 L to the left: the hull (``finbody.transient``,
    from rest at the origin) swims forward and left into its radius; the mirrored route with the
    mirrored map swims the mirrored path (the hull's left-right symmetry, to round-off)."""
    L = follow.body_length(K8)
    assert L == pytest.approx(0.28)  # the fin's length, finbody's length scale

    def route(sign):
        return follow.route_from_dict({"robot": "knifefish8", "waypoint": [{"x_mm": 1e3 * L, "y_mm": sign * 300 * L}]})

    run = follow.follow_route(route(1), fin_map, "multibody", seconds=20.0)
    assert run.x[0] == 0 and run.y[0] == 0 and run.heading[0] == 0
    assert np.isfinite(run.reached[0]) and run.miss[0] < run.radii[0] == pytest.approx(0.5 * L)
    assert run.x[-1] > 0.5 * L  # forward
    mirror = follow.follow_route(route(-1), follow.mirror_map(fin_map), "multibody", seconds=20.0)
    assert mirror.times.shape == run.times.shape
    np.testing.assert_allclose(mirror.x, run.x, atol=1e-9 * L)
    np.testing.assert_allclose(mirror.y, -run.y, atol=1e-9 * L)
    np.testing.assert_allclose(mirror.heading, -run.heading, atol=1e-9)
    np.testing.assert_array_equal(mirror.cells[:, 1], 2 - run.cells[:, 1])


@pytest.mark.slow
def test_an_unstable_fin_hull_s_default_map_is_its_stable_gaits_and_its_hull_makes_the_sidestep():
    """``default_map`` on knifefish8 without its keel (an unstable straight course, finbody's
    "Stability"): the stable gaits alone (every cell's multiplier below 1); the loop measures a
    slow yaw (lag over ``SLOW_BEATS`` beats), takes the slow gains, and the hull reaches (5 L, 2 L)
    within its radius; the mirrored route with the mirrored map swims the mirrored path."""
    bare = dataclasses.replace(K8, hull_keel_span=0.0)
    cmap = follow.default_map(bare)
    assert cmap.multiplier is not None and np.all(cmap.multiplier < 1) and "stable gaits only" in cmap.note
    L = follow.body_length(bare)

    def route(sign):
        return follow.route_from_dict({"robot": "knifefish8", "waypoint": [{"x_mm": 5e3 * L, "y_mm": sign * 2e3 * L}]},
                                      preset=bare)

    run = follow.follow_route(route(1), cmap, "multibody")
    assert run.yaw_lag > follow.SLOW_BEATS * 0.5 and run.lead == run.yaw_lag
    assert run.kp == pytest.approx(min(follow.KP, 2 / run.yaw_lag))
    assert np.isfinite(run.reached[0]) and run.miss[0] < run.radii[0]
    mirror = follow.follow_route(route(-1), follow.mirror_map(cmap), "multibody")
    assert mirror.yaw_lag == pytest.approx(run.yaw_lag, rel=1e-9)
    np.testing.assert_allclose(mirror.y, -run.y, atol=1e-6 * L)


@pytest.mark.slow
def test_knifefish8_reaches_the_waypoint_in_mujoco_and_the_mirror_route_the_mirror_way(fin_map):
    """The same map in MuJoCo (``mujoco_fin.FinModel``: the hull and the fin's plates, an engine
    the map's model is not): the closed loop reaches the waypoint ahead and to the left; the
    mirrored route with the mirrored map swims the mirrored path (MuJoCo's model is mirror-symmetric)."""
    L = follow.body_length(K8)

    def route(sign):
        return follow.route_from_dict({"robot": "knifefish8", "waypoint": [{"x_mm": 1e3 * L, "y_mm": sign * 300 * L}]})

    run = follow.follow_route(route(1), fin_map, "mujoco", seconds=20.0)
    assert run.x[0] == pytest.approx(0, abs=1e-12) and run.y[0] == pytest.approx(0, abs=1e-12)
    assert np.isfinite(run.reached[0]) and run.miss[0] < run.radii[0]
    assert run.x[-1] > 0.3 * L
    mirror = follow.follow_route(route(-1), follow.mirror_map(fin_map), "mujoco", seconds=20.0)
    assert mirror.times.shape == run.times.shape
    np.testing.assert_allclose(mirror.x, run.x, atol=1e-9 * L)
    np.testing.assert_allclose(mirror.y, -run.y, atol=1e-9 * L)
    np.testing.assert_array_equal(mirror.cells[:, 1], 2 - run.cells[:, 1])


# ----------------------------------------------------------------------------- end to end (slow)

@pytest.fixture(scope="module")
def cmap():
    """The map ``simulate --follow`` builds (5 x 7 over 3 frequency levels)."""
    return commandmap.command_map(P, *follow.MAP_GRID,
                                  table=commandmap.candidate_table(P, frequencies=follow.MAP_FREQUENCIES))


def _route(sign):
    L = follow.body_length(P)
    return follow.route_from_dict({"robot": "carangiform4", "waypoint": [
        {"x_mm": 3e3 * L, "y_mm": 0.0}, {"x_mm": 3e3 * L, "y_mm": sign * 2e3 * L}]}), L


@pytest.mark.slow
def test_carangiform4_follows_a_turn_in_the_multibody_model_and_the_mirror_route_the_mirror_way(cmap):
    route, L = _route(1)
    run = follow.follow_route(route, cmap, "multibody")
    assert np.all(np.isfinite(run.reached)) and np.all(run.miss < run.radii) and run.reached[0] < run.reached[1]
    assert run.cross_track_rms < L
    mirror = follow.follow_route(_route(-1)[0], follow.mirror_map(cmap), "multibody")
    assert mirror.times.shape == run.times.shape
    np.testing.assert_allclose(mirror.x, run.x, atol=1e-6 * L)
    np.testing.assert_allclose(mirror.y, -run.y, atol=1e-6 * L)
    np.testing.assert_allclose(mirror.heading, -run.heading, atol=1e-6)
    np.testing.assert_allclose(mirror.reached, run.reached)


@pytest.mark.slow
def test_carangiform4_reaches_a_right_turn_it_once_circled(cmap):
    """1200 mm ahead, then 800 mm to the right: with the heading predicted the yaw's lag ahead
    (2.1 s) and the line of sight not, the robot circled the second waypoint at 370 mm for ever;
    predicting both, it reaches both, and the mirrored route too (the same map)."""
    for sign in (-1, 1):
        route = follow.route_from_dict({"robot": "carangiform4", "waypoint": [{"x_mm": 1200, "y_mm": 0},
                                                                              {"x_mm": 1200, "y_mm": sign * 800}]})
        run = follow.follow_route(route, cmap, "multibody")
        assert run.lead == run.yaw_lag > 1.0
        assert np.all(np.isfinite(run.reached)) and np.all(run.miss < run.radii), sign


@pytest.mark.slow
def test_carangiform4_follows_the_turn_in_mujoco(cmap):
    route, L = _route(1)
    run = follow.follow_route(route, cmap, "mujoco")
    assert np.all(np.isfinite(run.reached)) and np.all(run.miss < run.radii)
    assert run.cross_track_rms < L


@pytest.mark.parametrize("extra, message", [
    (["--preset", "carangiform4"], "--follow takes the robot from the route"),
    (["--map", "MAP"], "not a command map written by 'diffgait command-map'"),
    (["--seconds", "-1"], "--seconds -1 must lie in (0, 3600] s"),
])
def test_bad_options_with_a_route_are_one_line_and_exit_2(tmp_path, capsys, extra, message):
    route = _route_file(tmp_path, 'robot = "carangiform4"\n[[waypoint]]\nx_mm = 100\ny_mm = 0\n')
    (tmp_path / "map.json").write_text('{"speeds": [1]}', encoding="utf-8")
    extra = [str(tmp_path / "map.json") if a == "MAP" else a for a in extra]
    assert main(["simulate", "--follow", str(route), "--engine", "multibody", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
