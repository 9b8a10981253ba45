"""What a run records of how its kernels were built (summary.json kernel_compiler, _options)."""

from pyotm import _build


def test_the_record_holds_the_flags_meson_gives_every_kernel():
    record = _build.kernel_build()
    assert record["kernel_compiler"].startswith("GCC version ")  # gfortran, as meson.build asks
    assert {"-fopenmp", "-fno-math-errno"} <= set(record["kernel_compiler_options"].split())


def test_the_record_leaves_out_the_build_directories(monkeypatch):
    recorded = b"-fdiagnostics-color=always -I build.p -I/usr/include -J mod.p -march=x86-64 -O3 "
    monkeypatch.setattr(_build._kernels, "compiler_record",
                        lambda: (b"GCC version 12.2.0" + b" " * 200, recorded + b" " * 4000))
    assert _build.kernel_build() == {"kernel_compiler": "GCC version 12.2.0",
                                     "kernel_compiler_options": "-march=x86-64 -O3"}
