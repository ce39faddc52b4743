"""The WENO5 stage kernels compute H in vector code, blocks and tails alike.

Whether LLVM vectorises a loop can hinge on a detail that changes no value: in the eleventh
release, returning the tail count of ``kernels._cover`` as a bool instead of an int left the
8-node tail loop scalar, which halved the speed of a WENO5 march at 31^4 (3.9 s became 8.2 s)
while every stored bit stayed the same, so no value test could see it. This test reads the
machine code instead.

One node's WENO5 H divides six times (``_jp_correction``: once per side of the two speed axes,
once for each position axis), so a scalar copy of the H loop holds at least six scalar float32
divisions (``divss``/``vdivss``). Each kernel is recompiled from its Python function, without
the cache, for the signature a march uses (a kernel loaded from the cache has no assembly to
inspect): about half a minute each.
"""

from __future__ import annotations

import platform
import re

import numba
import pytest

from brtcli.model.scenario import with_overrides
from brtcli.solver import kernels as K
from brtcli.solver.march import Solver

SCALAR_DIVISIONS_PER_NODE = 6  # divisions in one node's WENO5 H (``_h_weno``, fast form)

pytestmark = pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"),
                                reason="reads x86-64 assembly")


@pytest.mark.parametrize("mode", [K.INTERMEDIATE, K.FINAL_IN_PLACE])
def test_weno5_h_loops_are_vector_code(smoke_scenario, mode):
    sc = with_overrides(smoke_scenario, grid__points=9, solver__t_max=0.1,
                        solver__accuracy="very_high", solver__snapshots=[])
    Solver(sc).run()  # the kernel's signature, as the march calls it
    kernel = K.FAST_STAGES[(5, mode)]
    fresh = numba.njit(parallel=True, fastmath=K.FASTMATH, error_model="numpy")(kernel.py_func)
    fresh.compile(kernel.signatures[0])
    asm = fresh.inspect_asm(fresh.signatures[0])
    packed = len(re.findall(r"\bv?divps\b", asm))
    scalar = len(re.findall(r"\bv?divss\b", asm))
    # the 16-node block loop and the 8-node tail loop each divide 6 times per vector
    assert packed >= 2 * SCALAR_DIVISIONS_PER_NODE, (packed, scalar)
    # a scalar H loop would add at least 6 scalar divisions; the final stage's time-window
    # interpolation (``_update``) may keep one in the never-taken remainder of its loop
    assert scalar < SCALAR_DIVISIONS_PER_NODE, (packed, scalar)
