"""Demonstrations (SPEC 2): validation, preprocessing and file formats."""

from __future__ import annotations

import numpy as np
import pytest

from dsguide import Demonstration, load_demonstrations
from dsguide.data import default_demonstration, synthesize_default_demonstration


def line_demo(T=300, rate=100.0, speed=0.1, rest=0):
    t = np.arange(T + 2 * rest) / rate
    s = np.clip(np.arange(T + 2 * rest) - rest, 0, T - 1) / rate * speed
    return Demonstration(t, np.column_stack([s, 0.5 * s]), name="line")


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("times", "positions", "velocities", "match"),
    [
        ([0.0, 1.0], [[0.0, 0.0], [np.nan, 1.0]], None, "NaN or inf"),
        ([0.0, np.inf], [[0.0, 0.0], [1.0, 1.0]], None, "times contain NaN or inf"),
        ([0.0], [[0.0, 0.0]], None, "at least 2 samples"),
        ([0.0, 1.0, 1.0], [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], None, "strictly increasing"),
        ([0.0, 2.0, 1.0], [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], None, "strictly increasing"),
        ([0.0, 1.0], [0.0, 1.0], None, r"shape \(T, n\)"),
        ([0.0, 1.0, 2.0], [[0.0, 0.0], [1.0, 1.0]], None, "3 times but 2 positions"),
        ([0.0, 1.0], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0]], "velocities must have the shape"),
        ([0.0, 1.0], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0], [np.nan, 0.0]], "velocities contain NaN"),
        ([0.0, 1.0, 2.0], [[0.3, 0.1]] * 3, None, "zero-length motion"),
    ],
)
def test_bad_demonstrations_raise_naming_the_demo(times, positions, velocities, match):
    with pytest.raises(ValueError, match=match) as err:
        Demonstration(times, positions, velocities, name="trial-7")
    assert "'trial-7'" in str(err.value)


# ---------------------------------------------------------------- preprocessing
def test_filter_gain_matches_first_order_butterworth():
    # filtfilt of a 1st-order Butterworth: |H(f)|^2, with bilinear pre-warping, for a sine
    rate, fc = 500.0, 3.0
    t = np.arange(0, 20, 1 / rate)
    for f, name in ((0.5, "slow"), (20.0, "fast")):
        x = 0.01 * np.sin(2 * np.pi * f * t)
        demo = Demonstration(t, np.column_stack([x, 0.3 * t]), name=name)
        out = demo.preprocess(segment=False).positions[:, 0]
        core = slice(len(t) // 4, 3 * len(t) // 4)
        warped = np.tan(np.pi * f / rate) / np.tan(np.pi * fc / rate)
        expected = 1.0 / (1.0 + warped**2)
        assert np.ptp(out[core]) / np.ptp(x[core]) == pytest.approx(expected, rel=0.01)


def test_finite_difference_velocity_and_segmentation():
    demo = line_demo(T=300, rate=100.0, speed=0.1, rest=50)
    out = demo.preprocess(filter=False)
    speed = np.linalg.norm(out.velocities, axis=1)
    assert speed[0] > 1e-3 and speed[-1] > 1e-3
    assert out.n_samples < demo.n_samples
    np.testing.assert_allclose(np.median(speed), 0.1 * np.hypot(1, 0.5), rtol=1e-9)
    assert out.times[0] == 0.0


def test_resampling_by_count_and_spacing():
    demo = line_demo()
    a = demo.preprocess(n_points=57)
    assert a.n_samples == 57 and np.allclose(np.diff(a.times), a.times[1])
    b = demo.preprocess(spacing=0.05)
    np.testing.assert_allclose(np.diff(b.times), 0.05, atol=1e-12)
    with pytest.raises(ValueError, match="not both"):
        demo.preprocess(n_points=10, spacing=0.1)
    with pytest.raises(ValueError, match="at least 2"):
        demo.preprocess(n_points=1)


def test_non_uniform_sampling_is_resampled_before_filtering():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.005, 0.015, 800))
    demo = Demonstration(t, np.column_stack([0.1 * t, np.sin(t)]), name="jittery")
    out = demo.preprocess(segment=False)
    assert np.ptp(np.diff(out.times)) < 1e-9
    np.testing.assert_allclose(out.positions[100:-100, 1], np.sin(out.times[100:-100] + t[0]), atol=5e-3)


def test_preprocessing_errors_name_the_problem():
    with pytest.raises(ValueError, match="half the sample rate"):
        line_demo(rate=5.0).preprocess(cutoff=3.0)
    still = Demonstration([0.0, 1.0, 2.0], [[0.0, 0.0], [1e-5, 0.0], [1e-5, 0.0]], name="still")
    with pytest.raises(ValueError, match="'still': never moves"):
        still.preprocess(filter=False)


# ---------------------------------------------------------------- I/O
@pytest.mark.parametrize("suffix", [".csv", ".npz"])
@pytest.mark.parametrize("with_velocity", [True, False])
def test_round_trip(tmp_path, suffix, with_velocity):
    rng = np.random.default_rng(1)
    demo = Demonstration(
        np.arange(20) * 0.01, rng.normal(size=(20, 3)), rng.normal(size=(20, 3)) if with_velocity else None, name="rt"
    )
    back = Demonstration.load(demo.save(tmp_path / f"d{suffix}"))
    np.testing.assert_array_equal(back.times, demo.times)
    np.testing.assert_array_equal(back.positions, demo.positions)
    assert (back.velocities is None) == (not with_velocity)
    if with_velocity:
        np.testing.assert_array_equal(back.velocities, demo.velocities)
    assert back.name == "rt"
    assert len(load_demonstrations(tmp_path)) == 1


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("x0,x1\n0,1\n", "must start with 't'"),
        ("t,x0,x2\n0,1,2\n", "x0..x"),
        ("t,x0,x1,v0\n0,1,2,3\n", "velocity columns"),
        ("t,x0,x1,speed\n0,1,2,3\n", "unknown column"),
        ("t,x0,x1\n0,1,2\n1,2\n", "line 3: expected 3 values"),
        ("t,x0,x1\n0,1,2\n1,abc,2\n", "line 3: column 'x0' is not a number: 'abc'"),
        ("t,x0,x1\n", "no samples"),
        ("t,x0,x1\n0,0,0\n0,1,1\n", "strictly increasing"),
    ],
)
def test_malformed_csv(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        Demonstration.load(path)


def test_unknown_file_type_and_bad_npz(tmp_path):
    with pytest.raises(ValueError, match="unknown"):
        Demonstration.load(tmp_path / "d.txt")
    np.savez(tmp_path / "d.npz", positions=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="missing array"):
        Demonstration.load(tmp_path / "d.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"no \.csv or \.npz"):
        load_demonstrations(tmp_path / "empty")


# ---------------------------------------------------------------- the built-in data
def test_shipped_demonstration_is_the_documented_synthesis():
    shipped, made = default_demonstration(), synthesize_default_demonstration()
    np.testing.assert_array_equal(shipped.times, made.times)
    np.testing.assert_array_equal(shipped.positions, made.positions)
    assert shipped.dim == 2 and shipped.sample_rate == pytest.approx(500.0)


def test_built_in_demonstration_segments_off_its_rests():
    raw = default_demonstration()
    out = raw.preprocess()
    assert 7.0 < out.duration < raw.duration
    assert np.linalg.norm(out.velocities, axis=1).max() < 0.2  # below the DS speed cap
