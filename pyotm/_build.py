"""How this installation's kernels were built: the Fortran compiler's own record of its version
and flags (a run's summary.json keeps both, so that two runs that differ at round-off can be
told apart by their builds, e.g. one with FFLAGS=-march=native)."""

from . import _kernels


def _text(value) -> str:
    return (value.decode(errors="replace") if isinstance(value, bytes) else str(value)).strip()


def kernel_build() -> dict[str, str]:
    """``kernel_compiler`` and ``kernel_compiler_options``: the version and the options of the
    compiler of the kernels (Fortran 2008 ``compiler_version()`` and ``compiler_options()``),
    the options less the build's include and module directories and its diagnostics' colour."""
    version, options = _kernels.compiler_record()
    words, kept = iter(_text(options).split()), []
    for word in words:
        if word in ("-I", "-J"):
            next(words, None)
        elif not word.startswith(("-I", "-J", "-fdiagnostics-color")):
            kept.append(word)
    return {"kernel_compiler": " ".join(_text(version).split()),
            "kernel_compiler_options": " ".join(kept)}
