"""A compile that takes seconds says so on stderr before it starts (off a terminal too, where
no progress bar shows), once: a cached library is loaded without a word."""

from __future__ import annotations

import casadi as ca
import pytest

from vifs_sym import cache

pytestmark = pytest.mark.skipif(cache.compiler() is None, reason="no C compiler")


def _big(name: str) -> ca.Function:
    """A Function whose C source is over 100 kB (the size a compile of seconds has)."""
    x = ca.SX.sym("x", 40)
    y = x
    for k in range(30):
        y = ca.sin(y * (1 + k / 100.0)) + ca.cos(y[::-1]) * y
    return ca.Function(name, [x], [y])


def test_a_long_compile_says_so_once_on_stderr(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(cache.ENV, str(tmp_path / "cache"))
    f = _big("vifs_test_big")
    cache.compile_function(f, ("-O0",))  # -O0: the test pays little for the size
    err = capsys.readouterr().err
    assert err.count("vifs_sym: compiling vifs_test_big to C (once; about ") == 1, err
    g = cache.compile_function(f, ("-O0",))  # in the cache now: loaded, nothing said
    assert capsys.readouterr().err == ""
    assert g.name() == "vifs_test_big" and float(g(ca.DM.ones(40))[0]) == pytest.approx(
        float(f(ca.DM.ones(40))[0]), rel=1e-12)


def test_a_small_compile_is_silent(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(cache.ENV, str(tmp_path / "cache"))
    x = ca.SX.sym("x")
    cache.compile_function(ca.Function("vifs_test_small", [x], [x ** 3]), ("-O0",))
    assert "compiling" not in capsys.readouterr().err
