"""The matcher registry: one way to register, ``@register_matcher("name")``.

The registry is a plain dict (:data:`MATCHERS`, name -> class) filled by the decorator when a
matcher's module is imported; :mod:`mcsmatch.matching` imports the built-in matchers, so
``import mcsmatch`` is enough to have them all. This module imports nothing from the matchers
themselves, so a matcher module can import it without a cycle.

Examples
--------
>>> from mcsmatch import FeatureSet
>>> from mcsmatch.matching import BaseMatcher, Candidates
>>> @register_matcher("nothing")
... class NothingMatcher(BaseMatcher):
...     '''Finds no candidate pose, ever.'''
...     def candidates(self, ref, query, *, deadline=None):
...         return Candidates()
>>> fs = FeatureSet.from_points([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
>>> get_matcher("nothing").match(fs, fs).reason
'no candidate pose'
>>> unregister_matcher("nothing") is NothingMatcher
True
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:  # pragma: no cover
    from .protocol import Matcher

__all__ = ["MATCHERS", "register_matcher", "unregister_matcher", "get_matcher",
           "available_matchers"]

#: name -> matcher class, filled by :func:`register_matcher`.
MATCHERS: dict[str, type] = {}

_T = TypeVar("_T", bound=type)

# names the CLI gives a meaning of its own ("all") or splits on (",")
_RESERVED = {"all"}


def register_matcher(name: str) -> Callable[[_T], _T]:
    """Class decorator: register a matcher class under ``name`` (and set its ``name``).

    Parameters
    ----------
    name : str
        Registry name, as given to :func:`get_matcher`, ``mcsmatch.match(method=...)`` and the
        CLI's ``--matcher``. Non-empty, no whitespace or commas, not ``"all"``.

    Raises
    ------
    TypeError
        If used bare (``@register_matcher`` without a name), or the class lacks the
        :class:`~mcsmatch.matching.protocol.Matcher` methods (``candidates`` and ``match``).
    ValueError
        If the name is malformed or already taken by a different class.
    """
    if not isinstance(name, str):
        raise TypeError("use @register_matcher('name'): the registry name is required, got "
                        f"{name!r}")
    if not name or name in _RESERVED or any(c.isspace() or c == "," for c in name):
        raise ValueError(f"invalid matcher name {name!r}: non-empty, no whitespace or commas, "
                         f"not one of {sorted(_RESERVED)}")

    def decorate(cls: _T) -> _T:
        if not isinstance(cls, type):
            raise TypeError(f"@register_matcher({name!r}) decorates a class, got {cls!r}")
        missing = [m for m in ("candidates", "match") if not callable(getattr(cls, m, None))]
        if missing:
            raise TypeError(f"matcher class {cls.__qualname__} lacks {missing} (see "
                            "mcsmatch.matching.protocol.Matcher)")
        old = MATCHERS.get(name)
        if old is not None and old is not cls and (old.__module__, old.__qualname__) != (
                cls.__module__, cls.__qualname__):   # the same class re-imported is fine
            raise ValueError(f"matcher name {name!r} is already registered to "
                             f"{old.__module__}.{old.__qualname__}")
        cls.name = name
        MATCHERS[name] = cls
        return cls

    return decorate


def unregister_matcher(name: str) -> type:
    """Remove a matcher from the registry and return its class (tests, plug-in reloads)."""
    try:
        return MATCHERS.pop(name)
    except KeyError:
        raise ValueError(f"no matcher registered as {name!r}; registered: "
                         f"{available_matchers()}") from None


def available_matchers() -> list[str]:
    """The registered names, sorted."""
    return sorted(MATCHERS)


def get_matcher(name: str, **params: Any) -> Matcher:
    """Build a registered matcher.

    Keyword parameters that belong to :class:`~mcsmatch.matching.base.AcceptanceParams`
    (``d_max``, ``min_matches``, ``gate_distance``, ``gate_angle``...) go there; the rest go to
    the matcher's own parameters.

    Raises
    ------
    ValueError
        For an unknown name; the message lists the valid ones.
    """
    from .base import AcceptanceParams

    try:
        cls = MATCHERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown matcher {name!r}; choose one of {available_matchers()}"
                         ) from None
    if not params:   # the defaults: one shared (frozen) instance, not a new validation
        return cls(acceptance=_default_acceptance())
    fields = set(AcceptanceParams.__dataclass_fields__)
    acc = {k: params.pop(k) for k in list(params) if k in fields}
    acceptance = params.pop("acceptance", None)
    if acceptance is not None and acc:
        raise TypeError(f"pass either acceptance= or its fields {sorted(acc)}, not both")
    acceptance = acceptance or (AcceptanceParams(**acc) if acc else _default_acceptance())
    return cls(acceptance=acceptance, **params)


@functools.lru_cache(maxsize=1)
def _default_acceptance():
    """``AcceptanceParams()``, built once (frozen, so one instance serves every matcher)."""
    from .base import AcceptanceParams

    return AcceptanceParams()
