"""Presets: the paper's numbers, consistent geometry, defaults inside every ray's reach."""

import math

import numpy as np
import pytest

import diffgait as dg


def test_known_presets_and_unknown_name():
    assert set(dg.preset_names()) >= {"knifefish8", "manta", "paper-serial"}
    with pytest.raises(ValueError, match=r"unknown preset 'tuna'; known presets: knifefish8, manta, paper-serial"):
        dg.get_preset("tuna")


def test_paper_values_are_carried():
    serial = dg.get_preset("paper-serial").chain
    assert serial.link_lengths == (0.170, 0.120) and serial.active_length == 0.300
    assert serial.wavelength == 1.200
    assert float(serial.envelope(0.3)) == pytest.approx(0.090)  # 0.001 x^2 (mm) at 300 mm
    manta = dg.get_preset("manta")
    assert len(manta.ray_positions) == 3 and manta.chain_on_ray == 1 and manta.kind == "hybrid"
    fin = manta.ray_positions[-1] - manta.ray_positions[0]
    assert fin / manta.wavelength == pytest.approx(0.4)  # a rajiform fin carries 0.4 waves
    assert len(dg.get_preset("knifefish8").ray_positions) == 8


@pytest.mark.parametrize("name", ["knifefish8", "manta", "paper-serial"])
def test_geometry_and_limits_are_consistent(name):
    p = dg.get_preset(name)
    n = len(p.ray_positions)
    assert len(p.ray_lengths) == len(p.ray_names) == len(p.ray_limits) == n
    assert all(r > 0 for r in p.ray_lengths) and np.all(np.diff(p.ray_positions) > 0)
    assert p.frequency > 0 and p.wavelength > 0 and p.speed_limit > 0
    assert all(0 < lim <= math.pi / 2 for lim in p.ray_limits)
    if p.chain is not None:
        assert sum(p.chain.link_lengths) <= p.chain.active_length
        assert len(p.chain.joint_names) == len(p.chain.link_lengths) == len(p.chain.joint_limits)


@pytest.mark.parametrize("name", ["knifefish8", "manta"])
@pytest.mark.parametrize("m", [None, 0.5, 1.0, 2.0])
def test_default_gaits_fit_the_rays_and_the_servo_limits(name, m):
    p = dg.get_preset(name)
    params = p.gait_params(m=m, harmonics=None if m is None else 3)
    t = dg.sample_times(p.frequency, 200.0)
    for angle in dg.ANGLE_FORMS:
        theta = np.asarray(dg.ray_angles(t, p.rays(), params, angle))
        assert np.all(np.abs(theta) <= np.asarray(p.ray_limits))
