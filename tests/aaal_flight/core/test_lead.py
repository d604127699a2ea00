"""The phase lead (1 + τ_lead s)/(1 + τ_lag s) on the horizontal command (core/lead.py):
settled start, the exact step of its lag, the phase it gives back (docs/control.md §10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aaal_flight.core.lead import PhaseLead
from aaal_flight.core.velocity_layer import VelocityLayerConfig

LEAD_S, LAG_S = VelocityLayerConfig().lead_s, VelocityLayerConfig().lead_lag_s  # shipped


def test_that_a_constant_command_passes_unchanged_from_the_first_step():
    lead = PhaseLead(LEAD_S, LAG_S)
    u = np.array([1.5, -0.7, 2.0])
    for dt in (0.02, 0.0, 0.013, 0.05):
        assert lead.apply(dt, u) == pytest.approx(u, abs=1e-15)


def test_that_a_step_jumps_by_the_ratio_then_decays_as_the_exact_lag():
    lead = PhaseLead(LEAD_S, LAG_S)
    r = LEAD_S / LAG_S
    lead.apply(0.02, np.zeros(3))
    step = np.array([1.0, -2.0, 3.0])
    y = np.zeros(2)
    for dt in (0.01, 0.03, 0.0, 0.02):
        y = y + (1.0 - math.exp(-dt / LAG_S)) * (step[:2] - y)
        out = lead.apply(dt, step)
        assert out[:2] == pytest.approx(r * step[:2] + (1.0 - r) * y, rel=1e-12)
        assert out[2] == step[2]  # z is not led


def test_that_the_input_is_not_modified():
    lead = PhaseLead(LEAD_S, LAG_S)
    lead.apply(0.02, np.zeros(3))
    u = np.array([1.0, 1.0, 1.0])
    lead.apply(0.02, u)
    assert u.tolist() == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("omega", [3.0, 6.5, 10.0])
def test_that_the_lead_gives_back_the_phase_of_its_transfer_function(omega):
    # sampled at 1 kHz, long past the start: the phase and gain of (1 + 0.25 s)/(1 + 0.04 s)
    lead, dt = PhaseLead(LEAD_S, LAG_S), 1e-3
    t = np.arange(0.0, 6.0, dt)
    out = np.array([lead.apply(dt, np.array([math.sin(omega * ti), 0.0, 0.0]))[0]
                    for ti in t])
    keep = t > 2.0  # the lag has settled (50 τ_lag)
    basis = np.column_stack([np.sin(omega * t[keep]), np.cos(omega * t[keep])])
    (a, b), *_ = np.linalg.lstsq(basis, out[keep], rcond=None)
    h = (1 + 1j * omega * LEAD_S) / (1 + 1j * omega * LAG_S)
    # the lag is stepped with the sample at the end of each step (not the exact ZOH of the
    # sine): a fraction of a degree and ~1 % of gain at 1 kHz
    assert math.degrees(math.atan2(b, a)) == pytest.approx(math.degrees(np.angle(h)), abs=0.3)
    assert math.hypot(a, b) == pytest.approx(abs(h), rel=0.02)  # the same step, on the gain


@pytest.mark.parametrize("omega, degrees", [(3.0, 30.0), (6.5, 44.0), (10.0, 46.0)])
def test_that_the_shipped_lead_gives_the_phase_its_docs_say(omega, degrees):
    # core/lead.py and docs/control.md §10: +30° at 3 rad/s, +44° at 6.5, 46° at most at 10
    h = (1 + 1j * omega * LEAD_S) / (1 + 1j * omega * LAG_S)
    assert math.degrees(np.angle(h)) == pytest.approx(degrees, abs=0.5)


def test_that_reset_starts_settled_again():
    lead = PhaseLead(LEAD_S, LAG_S)
    lead.apply(0.02, np.zeros(3))
    lead.reset()
    u = np.array([2.0, -1.0, 0.5])
    assert lead.apply(0.02, u) == pytest.approx(u, abs=1e-15)


def test_that_no_lead_passes_the_command_through():
    lead = PhaseLead(0.0, LAG_S)
    lead.apply(0.02, np.zeros(3))
    u = np.array([2.0, -1.0, 0.5])
    assert lead.apply(0.02, u).tolist() == u.tolist()
