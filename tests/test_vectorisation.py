"""The stage kernels compute H in vector code: WENO5's blocks and tails alike, and the H loop
of first order and ENO2.

Whether LLVM vectorises a loop can hinge on a detail that changes no value: in the eleventh
release, returning the tail count of ``kernels._cover`` as a bool instead of an int left the
8-node tail loop scalar, which halved the speed of a WENO5 march at 31^4 (3.9 s became 8.2 s)
while every stored bit stayed the same, so no value test could see it. This test reads the
machine code instead.

One node's WENO5 H divides six times (``_jp_correction``: once per side of the two speed axes,
once for each position axis), so a scalar copy of the H loop holds at least six scalar float32
divisions (``divss``/``vdivss``). A kernel compiled in this process has its machine code at
hand; one loaded from the cache has none (Numba returns a placeholder), so it is recompiled
from its Python function, without the cache, for the signature a march uses: about a minute
each. The suite runs this module first (``conftest.COMPILE_HEAVY_FIRST``), so in a cold cache
(a fresh clone, CI) these tests compile the kernels themselves.
"""

from __future__ import annotations

import platform
import re

import numba
import pytest

from brtcli.model.scenario import with_overrides
from brtcli.solver import kernels as K
from brtcli.solver.march import SCHEMES, Solver

SCALAR_DIVISIONS_PER_NODE = 6  # divisions in one node's WENO5 H (``_h_weno``, fast form)
# multiply-class instructions: products and fused multiply-adds, packed (ps) or scalar (ss)
PACKED_MULTIPLIES = r"\b(?:vmulps|vf(?:n?m(?:add|sub))\d{3}ps)\b"
SCALAR_MULTIPLIES = r"\b(?:vmulss|vf(?:n?m(?:add|sub))\d{3}ss)\b"

pytestmark = pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"),
                                reason="reads x86-64 assembly")


def _stage_assembly(smoke_scenario, accuracy: str, mode: int) -> str:
    """The machine code of the stage kernel of level ``accuracy`` in ``mode`` for the march's
    signature: the kernel's own if this process compiled it, else a recompiled copy's."""
    sc = with_overrides(smoke_scenario, grid__points=9, solver__t_max=0.1,
                        solver__accuracy=accuracy, solver__snapshots=[])
    Solver(sc).run()  # the kernel's signature, as the march calls it
    kernel = K.FAST_STAGES[(SCHEMES[accuracy].space_order, mode)]
    signature = kernel.signatures[0]
    if kernel.stats.cache_misses[signature]:  # compiled here, not loaded from the cache
        return kernel.inspect_asm(signature)
    fresh = numba.njit(parallel=True, fastmath=K.FASTMATH, error_model="numpy")(kernel.py_func)
    fresh.compile(signature)
    return fresh.inspect_asm(signature)


@pytest.mark.parametrize("mode", [K.INTERMEDIATE, K.FINAL_IN_PLACE])
def test_weno5_h_loops_are_vector_code(smoke_scenario, mode):
    asm = _stage_assembly(smoke_scenario, "very_high", mode)
    packed = len(re.findall(r"\bv?divps\b", asm))
    scalar = len(re.findall(r"\bv?divss\b", asm))
    # the 16-node block loop and the 8-node tail loop each divide 6 times per vector
    assert packed >= 2 * SCALAR_DIVISIONS_PER_NODE, (packed, scalar)
    # a scalar H loop would add at least 6 scalar divisions; the final stage's time-window
    # interpolation (``_update``) may keep one in the never-taken remainder of its loop
    assert scalar < SCALAR_DIVISIONS_PER_NODE, (packed, scalar)


@pytest.mark.parametrize(("accuracy", "mode"), [("low", K.FINAL), ("high", K.FINAL_IN_PLACE)])
def test_first_order_and_eno2_h_loops_are_vector_code(smoke_scenario, accuracy, mode):
    """``_row``'s H loop runs over whole 8-node blocks, but its trip count is known only at run
    time, so LLVM keeps a scalar copy of the loop body for a remainder that never runs. When
    the loop is vectorised, the kernel also holds the vector copy, with at least as many packed
    products and FMAs as the scalar copy has scalar ones (44 against 20 for first order, 68
    against 36 for ENO2, measured on AVX-512); when it is not, the only packed ones left
    are the update loop's, 12. One mode per order: the modes differ only in
    ``_update``, not in the H loop."""
    asm = _stage_assembly(smoke_scenario, accuracy, mode)
    packed = len(re.findall(PACKED_MULTIPLIES, asm))
    scalar = len(re.findall(SCALAR_MULTIPLIES, asm))
    assert packed >= scalar > 0, (packed, scalar)
