"""The README's worked examples are what the commands print (docs/generate.py): the quick
ones rerun and compared, the study's counts checked against its plan."""

import importlib.util
import re

import pytest

from fvsolver.case import load_case
from fvsolver.pipeline import flow_key


def _generator(root):
    spec = importlib.util.spec_from_file_location("generate", root / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_normalising_keeps_every_number_but_times_and_the_limit(root):
    gen = _generator(root)
    line = "memory: estimated peak 0.479 GB (limit 20.2 GB), 33 iterations, 5.0 s, 60 s loop"
    assert gen.normalised(line) == ("memory: estimated peak 0.479 GB (limit <m> GB), 33 "
                                    "iterations, <t> s, <t> s loop")
    assert gen.differences("a 74 iterations 1.0 s\n", "a 33 iterations 2.0 s\n")
    assert not gen.differences("a 33 iterations 1.0 s\n", "a 33 iterations 2.0 s\n")
    assert gen.normalised("residual 1.216e-12, balance error -5.8e-12, residual 2.1e-03") == \
        "residual <round-off>, balance error <round-off>, residual 2.1e-03"


@pytest.mark.slow
def test_the_readme_examples_are_what_the_commands_print(root):
    """The capillary run (with its paragraph), the loop and docs/loop.md's tables, rerun:
    every number the same but the times (a drift fails here: `python docs/generate.py`)."""
    gen = _generator(root)
    texts = {f: f.read_text() for f in gen.FILES}
    printed, paragraphs = gen.generate(texts)
    assert len(printed) >= 2 and len(paragraphs) == len(gen.PARAGRAPHS) - len(gen.LONG_PARTS)
    diff = [line for f, old in texts.items()
            for line in gen.differences(old, gen.apply(old, printed, paragraphs), f.name)]
    assert not diff, "stale (python docs/generate.py):\n" + "\n".join(diff)


def test_the_readme_study_line_counts_what_the_study_plans(root):
    from fvsolver.study import plan

    text = (root / "README.md").read_text()
    m = re.search(r"\$ \.venv/bin/fvsolver run cases/capillary_theta\.toml[^`]*?\n"
                  r"capillary_theta: (\d+) points \((\d+) solved, 0 finished before, 0 "
                  r"failed\), (\d+) Stokes solves", text)
    assert m, "the study example is missing"
    points = plan(load_case(root / "cases" / "capillary_theta.toml"))
    groups = {flow_key(p.case) for p in points}
    assert [int(g) for g in m.groups()] == [len(points), len(points), len(groups)]
