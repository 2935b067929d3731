"""Sampled-data controllers: the discrete-time form of every controller kind, and its C code.

    import oscadapt as oa
    ctrl = oa.digital.discretize("hardening-spring", Ts=0.01, method="exact")
    u = ctrl.step(x)            # x = [r - r_des, r' - r_des'] measured at t_k
    ctrl.state, ctrl.params, ctrl.reset()

See docs/sampled.md: the step convention, what each method does for each law, and the C export
(:func:`oscadapt.digital.c_export.export_c`, ``oscadapt export-c``).
"""

from .controller import DiscreteController, discretize
from .forms import Form
from .laws import METHODS

__all__ = ["DiscreteController", "Form", "METHODS", "discretize"]
