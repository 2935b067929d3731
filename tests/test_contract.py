"""The declaration contract fails fast, naming the part and the method: parameters taken out of
order, a kind registered twice, defaults that are not plain numbers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from oscadapt.nonlinear import CATALOGUE
from oscadapt.nonlinear.base import HybridElement, register
from oscadapt.parts import Part, declared_arity, param


@dataclass(frozen=True)
class _Swapped(HybridElement):
    """A relay whose map reads its parameters in the wrong order (M, delta swapped)."""

    M: float = param(1.0)
    delta: float = param(0.1)

    @staticmethod
    def map(mode, mem, z, v, delta, M):
        return M if v > delta else -M


@dataclass(frozen=True)
class _Partial(HybridElement):
    """A map that takes one of its two parameters."""

    a: float = param(1.0)
    b: float = param(2.0)

    @staticmethod
    def map(mode, mem, z, v, b):
        return b * v


@dataclass(frozen=True)
class _Plain(HybridElement):
    k: float = param(2.0)

    @staticmethod
    def map(mode, mem, z, v, k):
        return k * v


@pytest.mark.parametrize("cls, shown", [(_Swapped, "map(mode, mem, z, v, delta, M)"),
                                        (_Partial, "map(mode, mem, z, v, b)")])
def test_parameters_out_of_order_are_refused_when_the_part_is_made(cls, shown):
    with pytest.raises(TypeError, match=rf"{cls.__qualname__}\.{shown.replace('(', '[(]').replace(')', '[)]')}"):
        cls()


def test_parameters_out_of_order_are_refused_on_first_use_too():
    with pytest.raises(TypeError, match="out of order"):
        declared_arity(_Swapped, "map", 4)


def test_a_declaration_in_order_is_taken():
    assert _Plain(k=3.0).output(0, 2.0, 0.0) == 6.0


def test_a_kind_registered_twice_is_refused():
    assert "deadzone" in CATALOGUE
    with pytest.raises(TypeError, match="'deadzone'.*already"):
        register("deadzone")(_Plain)
    assert CATALOGUE["deadzone"] is not _Plain


def test_the_same_class_registered_again_is_taken():
    register("_test-plain")(_Plain)
    register("_test-plain")(_Plain)  # a reload of its module
    del CATALOGUE["_test-plain"]


@pytest.mark.parametrize("default", [np.zeros(2), [1.0, "a"], {"a": 1.0}, True, "text", [None]])
def test_a_default_that_is_not_a_plain_number_is_refused_at_import(default):
    with pytest.raises(TypeError, match="default"):
        param(default)


@pytest.mark.parametrize("default", [1, 0.5, -2.0, (1.0, 2.0), ((1.0, 0.0), (0.0, 1.0)), [1.0], None])
def test_plain_defaults_are_taken(default):
    param(default)


def test_every_part_of_the_package_keeps_the_contract():
    """Each part class of the package, made with its defaults where it has them, passes."""
    from oscadapt.parts import check_declaration

    def subclasses(c):
        for s in c.__subclasses__():
            yield s
            yield from subclasses(s)

    import oscadapt.control.robust  # noqa: F401 - the laws and gates
    import oscadapt.plants.statespace  # noqa: F401
    import oscadapt.plants.stickslip  # noqa: F401

    checked = [c for c in set(subclasses(Part)) if not c.__name__.startswith("_") and c.__module__.startswith("oscadapt")]
    assert len(checked) > 30
    for cls in checked:
        check_declaration(cls)
