import contextlib

import pytest


@pytest.fixture
def no_array_copies(capfd):
    """Context manager that fails the test if f2py copies an array argument inside it.

    The extension is built with ``-DF2PY_REPORT_ON_ARRAY_COPY=1`` (see meson.build), so every copy
    f2py makes is printed on stderr as ``copied an array: ...``.
    """

    @contextlib.contextmanager
    def check():
        capfd.readouterr()
        yield
        err = capfd.readouterr().err
        assert "copied an array" not in err, f"f2py copied an array argument:\n{err}"

    return check
