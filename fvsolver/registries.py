"""The registries the case schema reads: the stages register what they offer, and a case's
names are checked against them when it is loaded (the case stage imports no stage to learn
them).

    VESSELS   geometry.kind -> vessel class   (:func:`fvsolver.geometry.vessel.register`)
    SCHEMES   oxygen.scheme -> scheme record  (:mod:`fvsolver.oxygen.schemes`)

(The backends of ``solver.backend`` register in :mod:`fvsolver.backends`.)  Importing
:mod:`fvsolver` imports every stage, so the registries are full before any case is read.
"""

from __future__ import annotations

VESSELS: dict[str, type] = {}
SCHEMES: dict[str, object] = {}


def registered(registry: dict, *extra: str):
    """A key's check: one of ``extra`` or the names in ``registry`` at the time of the
    check."""
    def check(value):
        names = (*extra, *registry)
        return None if value in names else f"must be one of {', '.join(names)}"

    return check


def names_doc(prefix: str, registry: dict, suffix: str = ""):
    """A key's meaning that lists the registry's names when it is read: ``prefix`` + the
    names joined + ``suffix``."""
    return lambda: prefix + ", ".join(registry) + suffix
