"""The vehicle's time_boot_ms mapped onto the local clock (vehicle_clock.py)."""

import numpy as np

from aaal_flight.edges.vehicle_clock import VehicleClock

BOOT_AT = 1000.0  # local time at which the vehicle booted


def test_that_samples_are_stamped_at_their_vehicle_time_plus_the_fastest_delay():
    rng = np.random.default_rng(1)
    vc = VehicleClock()
    errs = []
    for k in range(500):
        t_boot = 0.02 * k
        delay = 0.0005 + rng.exponential(0.004)  # a floor and a busy tail
        t = vc.to_local(t_boot, BOOT_AT + t_boot + delay)
        errs.append(t - (BOOT_AT + t_boot))
    errs = np.array(errs[50:])
    # arrival stamps would be late by 4.5 ms on average; these by the floor (and the smallest
    # draw of the tail) only
    assert errs.min() >= 0.0005 - 1e-12 and errs.max() < 0.0007


def test_that_a_busy_spell_does_not_lift_the_stamps_and_none_is_after_its_arrival():
    vc = VehicleClock(window_s=10.0)
    for k in range(100):  # 2 s of a quiet link
        vc.to_local(0.02 * k, BOOT_AT + 0.02 * k + 0.001)
    for k in range(100, 250):  # 3 s during which every sample comes 80 ms late
        t_boot = 0.02 * k
        arrival = BOOT_AT + t_boot + 0.080
        t = vc.to_local(t_boot, arrival)
        assert abs(t - (BOOT_AT + t_boot + 0.001)) < 1e-9 and t <= arrival


def test_that_the_offset_follows_a_reboot():
    vc = VehicleClock()
    for k in range(50):
        vc.to_local(100.0 + 0.02 * k, BOOT_AT + 100.0 + 0.02 * k + 0.001)
    # the vehicle rebooted at local 1200 s: its boot time starts again from 0
    t = vc.to_local(0.5, 1200.5 + 0.001)
    assert vc.resets == 1 and abs(t - 1200.501) < 1e-9


def test_that_an_old_minimum_leaves_the_window():
    vc = VehicleClock(window_s=2.0)
    vc.to_local(0.0, BOOT_AT + 0.0001)  # one very fast sample …
    for k in range(1, 200):  # … then 20 ms delays for 4 s
        t = vc.to_local(0.02 * k, BOOT_AT + 0.02 * k + 0.02)
    assert abs(vc.offset_s - (BOOT_AT + 0.02)) < 1e-9 and abs(t - (BOOT_AT + 3.98 + 0.02)) < 1e-9
