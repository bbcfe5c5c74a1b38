"""USD input asset and rollout export. The only package of modsnake_warp that imports ``pxr``.

- :mod:`.asset` writes a :class:`~modsnake_warp.spec.SnakeSpec` as a UsdPhysics articulation
  (``modsnake export-asset``); Newton loads it back with ``ModelBuilder.add_usd``
  (:func:`modsnake_warp.builder.build_model_from_usd`).
- :mod:`.rollout` writes recorded link poses and goals as a time-sampled stage; it never steps physics.
- :mod:`.cli` records rollouts of a policy (or random actions) and registers the ``export-asset`` and
  ``export-usd`` subcommands.

``pxr`` is imported lazily inside the functions that need it, so importing this package stays cheap.
"""

# pyright: reportAttributeAccessIssue=false
# (pxr (usd-core) ships compiled modules without type stubs: every attribute of theirs reads as unknown)

from __future__ import annotations

import os

from ..validate import ConfigError, out_file

#: Extensions a written USD file may have (text, crate, or let USD choose crate).
USD_EXTENSIONS = (".usda", ".usdc", ".usd")

#: The checked-in default asset (n = 2, k = 6) of a source checkout.
DEFAULT_ASSET = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                             "assets", "usd", "snake_2x6.usda")


def check_out_path(flag: str, out: str) -> str:
    """Refuse an output path that is not a USD file (:data:`USD_EXTENSIONS`) in an existing, writable folder.

    Returns the absolute path. Raises :class:`~modsnake_warp.validate.ConfigError` naming ``flag``.
    """
    return out_file(flag, out, USD_EXTENSIONS)


def _one_line(e: Exception) -> str:
    """The gist of an exception on one line (a Tf error's first message, without its C++ location)."""
    import re

    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    if not lines:
        return type(e).__name__
    m = re.search(r" : '(.*)'$", lines[0])
    return m.group(1) if m else lines[0]


def save_stage_atomically(stage, path: str, flag: str = "--out") -> None:
    """Export ``stage`` to a temp file beside ``path``, then rename it over ``path``.

    A failure leaves no file behind (neither the temp file nor a half-written ``path``).
    """
    folder = os.path.dirname(path)
    base, ext = os.path.splitext(os.path.basename(path))
    # USD picks the file format from the extension, so the temp name keeps it.
    tmp = os.path.join(folder, f".{base}.tmp{os.getpid()}{ext}")
    try:
        ok = stage.GetRootLayer().Export(tmp)
        if not ok or not os.path.isfile(tmp):
            raise ConfigError(f"{flag}: USD could not write {path}, allowed: a path in a writable folder")
        os.replace(tmp, path)
    except ConfigError:
        raise
    except Exception as e:  # USD raises Tf.ErrorException, OSError, ...
        raise ConfigError(f"{flag}: could not write {path} ({_one_line(e)}); allowed: a path in a writable folder") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def check_compliance(source) -> list[str]:
    """Run OpenUSD's compliance checks on a stage or file; returns one line per error or warning (empty = pass).

    Uses the UsdValidation framework (what ``usdchecker`` runs in OpenUSD >= 25.x: core, geometry, shading,
    physics, ... validators) and falls back to the older ``UsdUtils.ComplianceChecker`` where that is all
    there is.
    """
    from pxr import Usd

    try:
        from pxr import UsdValidation
    except ImportError:  # older usd-core: the Python compliance checker
        from pxr.UsdUtils.complianceChecker import ComplianceChecker  # pyright: ignore[reportMissingImports]

        if not isinstance(source, str):
            raise TypeError("check_compliance: this usd-core's ComplianceChecker needs a file path") from None
        checker = ComplianceChecker(rootPackageOnly=False, skipVariants=False, verbose=False)
        checker.CheckCompliance(source)
        return [f"error: {m}" for m in checker.GetErrors() + checker.GetFailedChecks()] + [
            f"warning: {m}" for m in checker.GetWarnings()
        ]
    stage = Usd.Stage.Open(source) if isinstance(source, str) else source
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    out = []
    for err in UsdValidation.ValidationContext(validators).Validate(stage):
        if err.GetType() in (UsdValidation.ValidationErrorType.Error, UsdValidation.ValidationErrorType.Warn):
            name = err.GetValidator().GetMetadata().name if err.GetValidator() else "?"
            out.append(f"{str(err.GetType()).rsplit('.', 1)[-1].lower()}: {name}: {err.GetMessage()}")
    return out
