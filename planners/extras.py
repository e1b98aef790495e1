"""The optional extras of the ``tsymp`` package and the one check made before using one.

:data:`EXTRAS` is the table of ``[project.optional-dependencies]`` in ``pyproject.toml``
(a test keeps the two equal): for each extra, the distributions it installs and the
module each one provides. Code that needs an optional module calls
:func:`require_extra` first; when the module cannot be imported it raises
:class:`MissingExtraError`, whose message names the extra and its install command::

    needs the 'rl' extra (stable_baselines3 is not installed): pip install 'tsymp[rl]'

The ``tsymp`` command line prints that message on one line and exits with status 2;
:func:`missing_extra` turns an ``ImportError`` raised deeper down (an import that was
not checked first) into the same error.
"""

from __future__ import annotations

from importlib import import_module

__all__ = ["EXTRAS", "MissingExtraError", "extra_of_module", "missing_extra", "require_extra"]

#: extra -> ((distribution as spelled in pyproject.toml, module it provides), ...)
EXTRAS: dict[str, tuple[tuple[str, str], ...]] = {
    "render": (("imageio", "imageio"), ("matplotlib", "matplotlib")),
    "rl": (("stable-baselines3", "stable_baselines3"), ("supersuit", "supersuit"),
           ("torch", "torch")),
    "rllib": (("ray", "ray"), ("torch", "torch")),
    "ipopt": (("casadi", "casadi"),),
    "dev": (("pytest", "pytest"), ("ruff", "ruff"), ("hypothesis", "hypothesis")),
    "docs": (("mkdocs", "mkdocs"), ("mkdocstrings", "mkdocstrings")),
}


class MissingExtraError(ImportError):
    """An optional module of an extra cannot be imported.

    Attributes:
        extra: The extra to install (a key of :data:`EXTRAS`).
        module: The module that could not be imported.
        feature: What needs it, or "" (then the message starts with "needs").
    """

    def __init__(self, extra: str, module: str, feature: str = "") -> None:
        self.extra, self.module, self.feature = extra, module, feature
        text = (f"needs the {extra!r} extra ({module} is not installed): "
                f"pip install 'tsymp[{extra}]'")
        super().__init__(f"{feature} {text}" if feature else text, name=module)


def _check_extra(extra: str) -> tuple[str, ...]:
    if extra not in EXTRAS:
        raise ValueError(f"`extra` must be one of {sorted(EXTRAS)}, got {extra!r}")
    return tuple(module for _, module in EXTRAS[extra])


def require_extra(extra: str, *modules: str, feature: str = "") -> None:
    """Imports `modules` (default: every module of `extra`) or raises :class:`MissingExtraError`.

    Args:
        extra: A key of :data:`EXTRAS`.
        *modules: Modules to import, each one of the extra's modules or a submodule of one
            (``"imageio.v2"``); none: all of the extra's modules.
        feature: What needs them, put in front of the message (e.g. ``"the GIF"``).

    Raises:
        MissingExtraError: If a module cannot be imported.
        ValueError: If `extra` is unknown or a module does not belong to it.
    """
    provided = _check_extra(extra)
    for module in modules:
        if module.split(".")[0] not in provided:
            raise ValueError(f"module {module!r} is not part of the {extra!r} extra; its "
                             f"modules are {list(provided)}")
    for module in modules or provided:
        try:
            import_module(module)
        except ImportError as err:
            raise MissingExtraError(extra, module, feature) from err


def extra_of_module(module: str) -> str | None:
    """The extra that provides `module` (or the package it is a submodule of), else None."""
    top = module.split(".")[0]
    for extra, pairs in EXTRAS.items():
        if any(top == provided for _, provided in pairs):
            return extra
    return None


def missing_extra(err: BaseException) -> MissingExtraError | None:
    """The :class:`MissingExtraError` behind `err`, else None.

    Follows `err`'s chain of causes; the first error that is a ``MissingExtraError``, or
    an ``ImportError`` of a module that one of :data:`EXTRAS` provides, is the answer.
    """
    seen: set[int] = set()
    current: BaseException | None = err
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, MissingExtraError):
            return current
        name = getattr(current, "name", None) if isinstance(current, ImportError) else None
        extra = extra_of_module(name) if name else None
        if extra is not None:
            return MissingExtraError(extra, name)
        current = current.__cause__ or current.__context__
    return None
