"""The method registry of ``solve()``.

A method is ``fn(ctx: SolveContext) -> Result``, registered under a name. This package
registers ``arm2air``, ``micp`` and ``nlp``; other packages (``baselines``) register theirs
under the entry-point group ``arm2air_opt.methods`` (name = the method's name, value = the
function), so ``arm2air_opt`` never imports them and ``solve(method=NAME)`` finds them once
they are installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Callable

from .._errors import InputError

if TYPE_CHECKING:
    from ..scene._result import Result
    from ._context import SolveContext

__all__ = ["METHOD_ENTRY_POINT_GROUP", "MethodSpec", "get_method", "methods", "register_method"]

METHOD_ENTRY_POINT_GROUP = "arm2air_opt.methods"

MethodFn = Callable[["SolveContext"], "Result"]


@dataclass(frozen=True)
class MethodSpec:
    name: str
    fn: MethodFn
    summary: str
    origin: str          # the package that registered it


_REGISTRY: dict[str, MethodSpec] = {}
_PLUGINS: dict | None = None      # name -> entry point, read once, each loaded on first use


def register_method(name: str, fn: MethodFn, summary: str = "", *, replace: bool = False) -> MethodFn:
    """Register ``fn`` as method ``name``; returns ``fn`` so it can decorate."""
    if not isinstance(name, str) or not name or name != name.strip():
        raise InputError("name", name, "must be a non-empty method name")
    if not callable(fn):
        raise InputError("fn", fn, "must be callable as fn(ctx) -> Result")
    if name in _REGISTRY and not replace and _REGISTRY[name].fn is not fn:
        raise InputError("name", name, f"is already registered (by {_REGISTRY[name].origin})")
    doc = summary or (fn.__doc__ or "").strip().split("\n")[0]
    _REGISTRY[name] = MethodSpec(name, fn, doc, getattr(fn, "__module__", "?").split(".")[0])
    return fn


def _plugins() -> dict:
    """The entry points of the group, by name; a name this package registered wins."""
    global _PLUGINS
    if _PLUGINS is None:
        _PLUGINS = {ep.name: ep for ep in entry_points(group=METHOD_ENTRY_POINT_GROUP)}
    return _PLUGINS


def methods() -> tuple[str, ...]:
    """The names of every method ``solve()`` can run: this package's, then the installed
    packages' (baselines), in name order. Listing loads nothing."""
    own = [n for n, s in _REGISTRY.items() if s.origin == "arm2air_opt"]
    rest = sorted(set(_plugins()) | {n for n, s in _REGISTRY.items() if s.origin != "arm2air_opt"})
    return tuple(own + [n for n in rest if n not in own])


def get_method(name: str) -> MethodSpec:
    """The registered method ``name`` (an installed package's is loaded now); an InputError
    that lists the choices, or says why a plug-in failed to load."""
    if not isinstance(name, str) or name not in methods():
        raise InputError("method", name, f"must be one of {list(methods())}")
    if name not in _REGISTRY:
        ep = _plugins()[name]
        try:
            fn = ep.load()
        except Exception as exc:  # a broken optional package must not look like a bad name
            raise InputError("method", name, f"is installed ({ep.value}) but failed to load: "
                             f"{type(exc).__name__}: {exc}") from exc
        register_method(name, fn)
    return _REGISTRY[name]
