"""The loop's wiring is written twice today: as Python for the reference engine
(:class:`oscadapt.sim.closedloop.ClosedLoop` with its ``_Wiring``,
:class:`oscadapt.sim.statespace.StateSpaceLoop`) and as the generated loop functions of the
compiled engine (:mod:`oscadapt.sim.fast.codegen`). Here the generated functions run as plain
Python (:meth:`~oscadapt.sim.fast.codegen.LoopCode.python_module`) against the reference
engine's wiring at random points, in random modes and memories, for the loops of every
scenario, variant and example: the field, the control, the slots' inputs, outputs and input
rates, and every output column must agree to rounding. A wiring edited in one place only fails
here, in a second, for any mode, before a run shows it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.scenarios.scenario import all_ids
from oscadapt.sim import ClosedLoop
from oscadapt.sim.fast import codegen, codes as C
from oscadapt.sim.statespace import StateSpaceLoop

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))
POINTS = 12


def _loops():
    """(name, loop) of every distinct loop in the scenarios, their variants and the examples."""
    out, seen = [], set()
    for source in [*all_ids(), *map(str, EXAMPLES)]:
        scenario = oa.load_scenario(source)
        for variant in ["main", *scenario.variant_names]:
            for k, seg in enumerate(scenario.variant(variant).schedule().segments):
                key = (codegen.structure_of(seg.loop), codegen.packed_parameters(seg.loop).tobytes(),
                       seg.loop.adapting)
                if key not in seen:
                    seen.add(key)
                    out.append((f"{Path(source).stem}/{variant}/{k}", seg.loop))
    return out


LOOPS = _loops()


def _discrete_state(loop, code, rng):
    """Random modes and memories: the reference engine's lists and the flat arrays."""
    modes, mems = [], []
    flat_modes = np.zeros(int(code.slot[0, C.META_NSLOT]) + 1, dtype=np.int64)
    flat_mems = np.zeros(int(code.slot[0, C.META_NMEM]) + 1)
    for i, slot in enumerate(loop.slots):
        el = slot.element
        mode = int(rng.choice(el.modes))
        lo, hi = code.slot[1 + i, C.SL_MEM_LO], code.slot[1 + i, C.SL_MEM_HI]
        mem = rng.uniform(-1.0, 1.0, hi - lo)
        modes.append(mode)
        mems.append(el.memory_value(mem))
        flat_modes[i] = mode
        flat_mems[lo:hi] = el.memory_array(mems[-1])
    return modes, mems, flat_modes, flat_mems


@pytest.mark.parametrize("name, loop", LOOPS, ids=[n for n, _ in LOOPS])
def test_the_generated_wiring_agrees_with_the_reference_engines(name, loop):
    code = codegen.generate(loop)
    gen = code.python_module()
    p = codegen.packed_parameters(loop)
    ns, ny = len(loop.slots), len(loop.state_names)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    close = dict(rtol=1e-12, atol=1e-12)
    for _ in range(POINTS):
        t = float(rng.uniform(0.0, 10.0))
        y = rng.normal(0.0, 0.7, ny)
        modes, mems, flat_modes, flat_mems = _discrete_state(loop, code, rng)
        s = np.zeros((C.N_ROWS, gen.WIDTH))
        dy = np.zeros(ny)
        gen.loop_inputs(t, y, flat_modes, flat_mems, p, loop.adapting, dy, s)
        if isinstance(loop, ClosedLoop):
            dy_ref, u, v, w, vd = loop.evaluate(t, y, modes, mems, rates=True)
            np.testing.assert_allclose(s[C.R_U, 0], u, **close)
            np.testing.assert_allclose(s[C.R_W, :ns], w, **close)
        else:
            assert isinstance(loop, StateSpaceLoop)
            dy_ref, v, vd = loop.evaluate(t, y, modes, mems)
        np.testing.assert_allclose(dy, dy_ref, **close)
        np.testing.assert_allclose(s[C.R_V, :ns], v, **close)
        np.testing.assert_allclose(s[C.R_VD, :ns], vd, **close)
        row = np.zeros(gen.WIDTH)
        gen.loop_record(t, y, flat_modes, flat_mems, p, loop.adapting, dy, s, row)
        outputs = loop.outputs(t, y, modes, mems)
        generated = dict(zip(code.columns, row[:len(code.columns)].tolist()))
        assert set(outputs) <= set(generated), name
        np.testing.assert_allclose([generated[k] for k in outputs], list(outputs.values()), **close)
        np.testing.assert_allclose([generated[k] for k in loop.state_names], y, rtol=0, atol=0)


def test_the_loops_cover_both_families_and_every_slot_kind():
    kinds = {type(loop).__name__ for _, loop in LOOPS}
    assert kinds == {"ClosedLoop", "StateSpaceLoop"}
    elements = [s.element for _, loop in LOOPS for s in loop.slots]
    assert any(el.has_memory for el in elements)  # a relay with hysteresis, a backlash
    assert any(el.slides for el in elements)  # a sign switch (stick-slip)
    assert {"AdaptationGate", "HoldGate", "ProjectionGate"} <= {type(el).__name__ for el in elements}
    assert any(loop.noise is not None for _, loop in LOOPS)
    assert any(loop.disturbance is not None for _, loop in LOOPS)
    assert len(LOOPS) >= 40
