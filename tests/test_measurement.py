"""Sensor and timing models (control/measurement.py) against independent computations."""

import math

import numpy as np
import pytest

from assistme_study.control import ControlTiming, RangeSensor, SpeedSensor, valid_ranges
from assistme_study.errors import ParameterError
from assistme_study.solver.params import WheelchairParams


def test_speed_sensor_statistics_match_its_parameters():
    s = SpeedSensor(noise_sd=0.005, resolution=0.0)
    m = s.measure(np.full(200_000, 0.3), np.random.default_rng(1))
    assert abs(m.mean() - 0.3) < 4 * 0.005 / math.sqrt(m.size)
    assert m.std(ddof=1) == pytest.approx(0.005, rel=0.01)


def test_speed_sensor_quantises_to_its_step():
    s = SpeedSensor(noise_sd=0.0, resolution=0.0025)
    m = s.measure([0.0012, 0.0013, -0.0063, 0.3], np.random.default_rng(0))
    np.testing.assert_allclose(m, [0.0, 0.0025, -0.0075, 0.3], atol=1e-15)


def test_default_encoder_step_is_one_count_per_period():
    # 1024-line quadrature encoder (4096 counts per revolution) on the 13-in wheel, at 10 Hz
    r = 13 * 0.0254 / 2
    assert SpeedSensor().resolution == pytest.approx(2 * math.pi * r / 4096 * 10)
    assert SpeedSensor.from_encoder(4096, 10).resolution == pytest.approx(SpeedSensor().resolution)


def test_ideal_sensors_report_the_truth():
    rng = np.random.default_rng(0)
    v = np.linspace(-0.3, 0.5, 7)
    np.testing.assert_array_equal(SpeedSensor.ideal().measure(v, rng), v)
    d = np.array([0.05, 1.0, 2.8])
    np.testing.assert_array_equal(RangeSensor.ideal().measure(d, rng), d)


def test_range_sensor_losses_and_bad_echoes_have_their_rates():
    s = RangeSensor(noise_sd=0.0, resolution=0.0, dropout=0.1, invalid=0.05)
    r = s.measure(np.full(100_000, 1.0), np.random.default_rng(2))
    assert np.isnan(r).mean() == pytest.approx(0.1, abs=0.005)
    assert (r == 0).mean() == pytest.approx(0.05, abs=0.004)
    ok = valid_ranges(r)
    assert ok.mean() == pytest.approx(0.85, abs=0.006)
    assert np.all(r[ok] == 1.0)


def test_nothing_in_view_gives_an_invalid_reading():
    r = RangeSensor.ideal().measure([np.inf, 3.5, 2.0], np.random.default_rng(0))
    assert valid_ranges(r).tolist() == [False, False, True]


def test_same_generator_state_same_readings():
    s = RangeSensor()
    a = s.measure(np.linspace(0.1, 2.5, 50), np.random.default_rng(7))
    b = s.measure(np.linspace(0.1, 2.5, 50), np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_timing_rederives_sigmas_from_the_physical_parameters():
    # the spec's sigma1, sigma2 at dt = 0.5 s; at other rates the same formula with dt
    p = ControlTiming(rate_hz=2).plant()
    assert p.sigma1 == pytest.approx(0.543546, abs=1e-6)
    assert p.sigma2 == pytest.approx(0.435560, abs=1e-6)
    p10 = ControlTiming(rate_hz=10).plant()
    ref = WheelchairParams()
    # both are linear in dt: sigma1 - 1 and sigma2 scale with dt
    assert (p10.sigma1 - 1) == pytest.approx((ref.sigma1 - 1) * 0.1 / 0.5)
    assert p10.sigma2 == pytest.approx(ref.sigma2 * 0.1 / 0.5)
    assert ControlTiming(rate_hz=10, latency_s=0.1).latency_steps == 1
    assert ControlTiming(rate_hz=20, latency_s=0.12).latency_steps == 2


@pytest.mark.parametrize(("factory", "match"), [
    (lambda: SpeedSensor(noise_sd=-1), "noise_sd"),
    (lambda: SpeedSensor(resolution=float("nan")), "resolution"),
    (lambda: RangeSensor(dropout=1.0), "dropout"),
    (lambda: RangeSensor(dropout=0.6, invalid=0.5), "dropout \\+ invalid"),
    (lambda: RangeSensor(r_min=3, r_max=2), "r_min < r_max"),
    (lambda: ControlTiming(rate_hz=0), "rate_hz"),
    (lambda: ControlTiming(latency_s=-0.1), "latency_s"),
])
def test_impossible_parameters_are_errors(factory, match):
    with pytest.raises(ParameterError, match=match):
        factory()
