"""The simulated tracker's own physics, held by its definitions (review 6, ST2, ST4, ST5):
the simulator is the truth most tests measure against, so its line of sight, its sample
standard deviation and its air spikes are checked here, in process, reply by reply
(``TrackerModel.handle``: one request line in, one framed reply out)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.tracker_sim import AIR_SPIKE_K, TrackerModel


def reply(model: TrackerModel, line: str) -> list[str]:
    """The reply's words, its checksum stripped."""
    return model.handle(line).rsplit("*", 1)[0].split()


REFLECTOR = np.array([1000.0, 0.0, 0.0])


@pytest.mark.parametrize("centre, blocked", [
    ((500.0, 30.0, 0.0), True),  # on the way, 30 mm off a 50 mm ball's centre
    ((500.0, 80.0, 0.0), False),  # beside it
    ((1100.0, 0.0, 0.0), False),  # on the line, but behind the reflector
    ((-100.0, 0.0, 0.0), False),  # on the line, but behind the tracker
    ((1040.0, 0.0, 0.0), True),  # the ball reaches back over the reflector
], ids=["between", "beside", "behind-the-reflector", "behind-the-tracker", "over-the-end"])
def test_an_obstacle_breaks_the_beam_only_between_tracker_and_reflector(centre, blocked):
    """The beam is the segment from S to the reflector, not the whole line (review 6, ST2)."""
    model = TrackerModel(lambda: REFLECTOR, (0.0, 0.0, 0.0), seed=1)
    model.obstacles.append((np.array(centre), 50.0))
    assert reply(model, "HOME") == ["OK"]
    said = reply(model, "MEAS? 1")
    assert said[0] == ("ERR" if blocked else "MEAS"), said
    assert ("beam" in said) == blocked


def test_the_reported_std_is_the_sample_standard_deviation() -> None:
    """MEAS? n's std is s with n − 1 in the denominator: over 4000 readings of n = 2 samples
    the mean of s² is σ² (it is σ²/2 with n; review 6, ST4). s² of one reading is σ² χ²₁, so
    the mean of 4000 has sd σ² √(2/4000) = 0.022 σ²; 5 sd: ±0.11."""
    sigma = 1e-3
    model = TrackerModel(lambda: REFLECTOR, (0.0, 0.0, 0.0), seed=2, sigma_offset=0.0,
                         sigma_ppm=0.0, sigma_sample=sigma)
    reply(model, "HOME")
    s2 = np.array([float(reply(model, "MEAS? 2")[4]) ** 2 for _ in range(4000)])
    assert abs(s2.mean() / sigma**2 - 1.0) < 5 * math.sqrt(2 / 4000)


def test_an_air_spike_adds_its_stated_kelvins_to_that_reply_only() -> None:
    """Two simulators of one seed, one with air_spike at rate 1 for one firing: its first
    ENV? reads AIR_SPIKE_K (5 K) warmer, to the printed mK; the next replies agree (the walk
    is the same; review 6, ST5)."""
    plain = TrackerModel(lambda: REFLECTOR, seed=3)
    spiky = TrackerModel(lambda: REFLECTOR, seed=3)
    spiky.set_fault("air_spike", 1.0, count=1)
    first = [float(reply(m, "ENV?")[1]) for m in (plain, spiky)]
    assert first[1] - first[0] == pytest.approx(AIR_SPIKE_K, abs=1.5e-3) and AIR_SPIKE_K == 5.0
    for _ in range(3):
        assert reply(plain, "ENV?") == reply(spiky, "ENV?")
