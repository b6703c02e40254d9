"""Walking a jaxpr and every jaxpr nested in it (loop bodies, conditional branches, custom
derivative and batching calls, nested jits), for tests that look at what a program contains."""

from __future__ import annotations


def _subjaxprs(value):
    """The jaxprs held by one equation parameter: a jaxpr, a closed jaxpr, or lists of them."""
    if isinstance(value, tuple | list):
        for v in value:
            yield from _subjaxprs(v)
    elif hasattr(value, "eqns"):
        yield value
    elif hasattr(value, "jaxpr"):
        yield value.jaxpr if hasattr(value.jaxpr, "eqns") else value.jaxpr.jaxpr


def equations(jaxpr):
    """Every equation of ``jaxpr`` (a jaxpr or a closed jaxpr) and of the jaxprs nested in it,
    depth first in program order."""
    for eqn in (jaxpr.jaxpr if hasattr(jaxpr, "jaxpr") else jaxpr).eqns:
        yield eqn
        for v in eqn.params.values():
            for sub in _subjaxprs(v):
                yield from equations(sub)
