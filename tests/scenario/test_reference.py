"""docs/scenario-reference.md: up to date with the generator, every key the parser accepts listed (the parser's
own list of allowed keys, asked with an unknown key), units for every key, defaults and bounds against the
dataclasses and the parser."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from aam_mujoco.comm import SimConfig
from aam_mujoco.scenario import ScenarioError, from_dict
from aam_mujoco.scenario.reference import _SECTIONS, UNITS, _with, markdown, reference, unit_of

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def refs():
    return reference()


def test_the_committed_reference_is_up_to_date(refs) -> None:
    assert (ROOT / "docs" / "scenario-reference.md").read_text() == markdown(refs), \
        "regenerate: python -m aam_mujoco.scenario.reference"


def _parser_keys(table: str) -> set[str]:
    """The keys the parser allows in a table, from its own error for an unknown key."""
    with pytest.raises(ScenarioError) as err:
        from_dict(_with(table, "zz_not_a_key", 1.0))
    match = re.search(r"allowed(?: keys)?: (.*)$", str(err.value))
    assert match, str(err.value)
    return {k.strip() for k in match.group(1).split(",")}


def test_every_key_the_parser_accepts_is_in_the_reference(refs) -> None:
    for table in _SECTIONS:
        listed = {r.key for r in refs if r.table == table}
        if table == "":
            listed |= {t for t in _SECTIONS if t}  # the top level also allows the tables
        assert _parser_keys(table) == listed, table
    text = markdown(refs)
    for r in refs:
        assert f"| `{r.key}` |" in text


def test_every_key_has_a_unit_and_units_name_real_keys(refs) -> None:
    dotted = {r.dotted for r in refs}
    assert set(UNITS) <= dotted, sorted(set(UNITS) - dotted)
    assert all(r.unit for r in refs)
    assert unit_of("twin", "sync_every") == "slots" and unit_of("safety", "margin_m") == "m"
    assert unit_of("twin", "min_rate_bps_hz") == "bit/s/Hz" and unit_of("sim", "noise_dbm") == "dBm"
    with pytest.raises(KeyError, match="unit"):
        unit_of("time", "mystery")


def test_defaults_are_the_dataclasses_and_sim_defaults_in_db(refs) -> None:
    by = {r.dotted: r for r in refs}
    assert by["time.slots"].default == "30" and by["corridor.points"].default == "required"
    assert by["safety.enabled"].default == "true" and by["render.cameras"].default == '["chase", "side", "top"]'
    config = SimConfig()
    assert float(by["sim.p_total_dbm"].default) == pytest.approx(10 * math.log10(config.p_total / 1e-3))
    assert float(by["sim.noise_dbm"].default) == pytest.approx(10 * math.log10(config.noise / 1e-3))
    assert float(by["sim.rho0_db"].default) == pytest.approx(10 * math.log10(config.rho0))


def _accepted(table: str, key: str, value) -> bool:
    try:
        from_dict(_with(table, key, value))
    except ScenarioError:
        return False
    return True


@pytest.mark.parametrize(("table", "key", "inside", "outside"), [
    ("time", "slots", 10_000, 10_001), ("disturbances", "gust_std", 50.0, 50.001), ("safety", "margin_m", 0.0, -1e-9),
    ("sim", "p_total_dbm", 60.0, 60.1), ("twin", "sync_every", 10_000, 10_001), ("fields", "c_tar", 10.0, 10.01)])
def test_listed_bounds_are_where_the_parser_refuses(refs, table, key, inside, outside) -> None:
    allowed = next(r.allowed for r in refs if r.table == table and r.key == key)
    assert f"{inside:g}" in allowed, allowed  # the bound listed is the last value the parser accepts
    assert _accepted(table, key, inside) and not _accepted(table, key, outside)
