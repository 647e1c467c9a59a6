"""Energy metrics (aam_mujoco.analysis.energy) from numbers, and a flown run's energy keys and series."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from aam_mujoco.analysis.energy import ENERGY_KEYS, energy_metrics, trapezoid_energy


def test_energy_metrics_from_numbers() -> None:
    out = energy_metrics([3.6e6, 7.2e6], [2e5, 3e5], 100.0, [2000.0, 0.0], 36e6,
                         [SimpleNamespace(time=5.0, vehicle=1, soc=0.19)])
    assert tuple(out) == ENERGY_KEYS
    assert out["electric_power_mean_w"] == [36e3, 72e3]
    assert out["energy_per_km_j"] == [1.8e6, None]
    assert out["min_soc"] == pytest.approx(0.8) and out["final_soc"] == pytest.approx([0.9, 0.8])
    assert out["reserve_breached"] == [{"time_s": 5.0, "evtol": 1, "soc": 0.19}]
    with pytest.raises(ValueError, match="usable_j"):
        energy_metrics([1.0], [1.0], 1.0, [1.0], 0.0)


def test_trapezoid_of_a_linear_power_ramp_is_exact() -> None:
    t = np.linspace(0.0, 10.0, 11)
    p = np.stack([100.0 * t, np.full(11, 5.0)], axis=1)
    assert np.allclose(trapezoid_energy(t, p), [5000.0, 50.0])


def test_a_run_reports_its_energy(three) -> None:
    """The run's meter agrees with its record series; the JSON keys are SI; with [energy] off they are absent."""
    from aam_mujoco.flight.runner import run

    res = run(three, slots=2, comm=False)
    m = res.metrics
    assert set(ENERGY_KEYS) <= set(m)
    assert np.allclose(res.electric_energy[-1], m["electric_energy_j"], rtol=1e-12)
    assert np.all(np.diff(res.electric_energy, axis=0) >= 0.0)
    assert np.allclose(res.state_of_charge[-1], m["final_soc"])
    assert all(80e3 < p < 400e3 for p in m["electric_power_mean_w"])       # 900 kg class: 80-400 kW
    assert "kWh" in res.summary() and "kW" in res.summary()
    off = run(three.replace(energy=three.energy.__class__(enabled=False)), slots=2, comm=False)
    assert not set(ENERGY_KEYS) & set(off.metrics) and off.electric_power is None
    assert np.array_equal(off.positions, res.positions)                    # accounting does not fly
