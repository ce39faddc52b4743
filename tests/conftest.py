"""Shared fixtures: scenarios and small computed stores (computed once per test session)."""

from __future__ import annotations

from pathlib import Path

import pytest

from brtcli.model.scenario import load_scenario, with_overrides
from brtcli.solver.compute import compute
from brtcli.store.zarr_store import open_store

ROOT = Path(__file__).resolve().parent.parent

# Modules whose tests compile the most Numba kernels (the WENO5 and reference-flux stage
# kernels take about a minute each in an empty cache), in the order they run first: with
# `make test`'s two workers (pytest-xdist, --dist worksteal) one worker starts on them while the
# other takes the rest of the suite, and whichever finishes first takes over the other's
# remaining tests. The machine-code tests come first, so that in an empty cache they compile
# the stage kernels in their own process and read their assembly without recompiling
# (test_vectorisation.py); test_solver.py's tests in that worker then find them compiled.
COMPILE_HEAVY_FIRST = ("test_vectorisation.py", "test_solver.py")


def pytest_collection_modifyitems(config, items):
    """Run the compile-heavy modules first, in COMPILE_HEAVY_FIRST's order, each module's tests
    in their own order (a stable sort: the collection is otherwise unchanged)."""
    rank = {name: i for i, name in enumerate(COMPILE_HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def png_size(path) -> tuple[int, int]:
    """(width, height) in pixels from a PNG file's header (IHDR)."""
    head = Path(path).read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def paper_scenario():
    return load_scenario(SCENARIOS / "paper.yaml")


@pytest.fixture(scope="session")
def smoke_scenario():
    """Paper physics, 17 points per axis, t_max = 4 s."""
    return load_scenario(SCENARIOS / "smoke.yaml")


@pytest.fixture(scope="session")
def smoke_store(tmp_path_factory, smoke_scenario):
    """A complete store of the smoke scenario (about a second to compute)."""
    path = tmp_path_factory.mktemp("stores") / "smoke" / "brt.zarr"
    compute(smoke_scenario, path)
    return open_store(path)


@pytest.fixture(scope="session")
def paper25_store(tmp_path_factory, paper_scenario):
    """The paper scenario on 25 points per axis with an 8 s horizon (about 10 s to compute)."""
    sc = with_overrides(paper_scenario, grid__points=25)
    path = tmp_path_factory.mktemp("stores") / "paper25" / "brt.zarr"
    compute(sc, path)
    return open_store(path)


@pytest.fixture(scope="session")
def paper25_certified(paper25_store):
    """The 25-point paper store certified by ``brtcli.certify`` for the paper's threshold
    th = -0.2 m, the default lookup rule and the look-ahead rule: rounds of 20,000 random starts
    and 300 tube nodes per goal against the worst-case and the random bang-bang human, a value
    margin per goal from the failures (measured: one round of repair, margin 0 / 0.355 m)."""
    from brtcli.certify import falsify as fz
    from brtcli.certify.repair import certify
    from brtcli.online.control import load_tables

    st = fz.VerifySettings(starts=20_000, tube_nodes=300, adversaries=("worst", "switch"),
                           threshold=-0.2, seed=3)
    res = certify(load_tables(paper25_store), st, max_rounds=8)
    assert res.certified
    return res
