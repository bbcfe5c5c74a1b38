"""Physics solvers of our own, shaped like Newton's (constructed from a ``newton.Model``, stepped with
``step(state_in, state_out, control, contacts, dt)``)."""

from .chain import SolverChain

__all__ = ["SolverChain"]
