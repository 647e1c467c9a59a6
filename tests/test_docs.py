"""README.md and the documentation site: the README's size limits, its links, and its Python snippets run as written.

The site itself (every page of mkdocs.yml's nav, internal links, the API reference) is checked by
`mkdocs build --strict`, which `make test` runs.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
SNIPPETS = re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)


def test_readme_is_short_with_short_lines() -> None:
    lines = README.splitlines()
    assert len(lines) <= 150
    assert [i + 1 for i, line in enumerate(lines) if len(line) > 200] == []


def test_readme_links_point_at_files_of_the_repository() -> None:
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    assert "docs/cli.md" in targets and "docs/reference/index.md" in targets
    assert [t for t in targets if "://" not in t and not (ROOT / t).is_file()] == []


def test_readme_has_one_snippet_for_python_gymnasium_pettingzoo_and_dm_control() -> None:
    assert len(SNIPPETS) == 4
    names = ["aam_mujoco.physics.world", "gym.make", "parallel_env", "suite.load"]
    assert all(name in snippet for snippet, name in zip(SNIPPETS, names, strict=True))


def test_readme_python_example_flies_to_its_waypoint() -> None:
    space: dict = {}
    exec(compile(SNIPPETS[0].replace("print(", "repr("), "README.md", "exec"), space)
    np.testing.assert_allclose(space["world"].positions, space["target"], atol=1.0)   # the comment's "≈"


def _run(index: int) -> dict:
    space: dict = {}
    exec(compile(SNIPPETS[index], "README.md", "exec"), space)
    return space


def test_readme_gymnasium_snippet_steps_and_its_reward_terms_sum_to_the_reward() -> None:
    space = _run(1)
    terms = [v for k, v in space["info"].items() if k.startswith("reward_") and k != "reward_terms"]
    assert len(terms) >= 3 and sum(terms) == pytest.approx(space["reward"])


def test_readme_pettingzoo_snippet_runs_until_no_agent_is_left() -> None:
    space = _run(2)
    assert space["env"].agents == [] and set(space["rewards"]) <= set(space["env"].possible_agents)


def test_readme_dm_control_snippet_steps_with_a_reward_in_the_unit_interval() -> None:
    space = _run(3)
    assert 0.0 <= space["time_step"].reward <= 1.0 and space["time_step"].observation
