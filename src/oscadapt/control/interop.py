"""python-control interop: the adaptive controller as a ``control.NonlinearIOSystem``.

Needs the optional dependency: ``pip install "oscadapt[control]"``.
"""

from __future__ import annotations

from ..errors import OscadaptError, ParameterError
from .theorem1 import OutputFeedbackAdaptive


def to_control(controller, name: str = "adaptive"):
    """The controller as a python-control system: states K (row by row) and phi, inputs y
    then z, outputs u; ``control.interconnect`` it with a plant by the signal names
    ``y[i]``, ``z[i]`` and ``u[i]``.

    Accepts an :class:`OutputFeedbackAdaptive` or anything with ``to_theorem1()``
    (the second-order :class:`~oscadapt.control.AdaptiveStateFeedback`).
    """
    try:
        import control
    except ImportError:
        raise OscadaptError('python-control is not installed: pip install "oscadapt[control]"') from None
    if not isinstance(controller, OutputFeedbackAdaptive):
        if not hasattr(controller, "to_theorem1"):
            raise ParameterError("controller", type(controller).__name__,
                                 "an adaptive controller (OutputFeedbackAdaptive or AdaptiveStateFeedback)")
        controller = controller.to_theorem1()
    ny, nz, nu = controller.ny, controller.nz, controller.nu

    def updfcn(t, x, inp, params):
        return controller.derivative(inp[:ny], inp[ny:ny + nz], x)

    def outfcn(t, x, inp, params):
        return controller.control(inp[:ny], x)

    return control.nlsys(updfcn, outfcn, name=name,
                         inputs=[f"y[{i}]" for i in range(ny)] + [f"z[{i}]" for i in range(nz)],
                         outputs=[f"u[{i}]" for i in range(nu)],
                         states=list(controller.state_names))
