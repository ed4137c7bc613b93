"""diffgait._aot: a program exported by one call and loaded by the next gives the plain call's
result exactly; the key follows the statics and the shapes; a broken cache falls back."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from diffgait import _aot


def _fn(scale):
    def fn(tree, x):  # a pytree in, a pytree out
        return {"y": jnp.sin(tree["a"] * x) * scale, "n": (jnp.sum(tree["b"]), x.shape[0])[0]}

    return fn


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DIFFGAIT_CACHE_DIR", str(tmp_path / "jax"))
    monkeypatch.setattr(_aot, "_loaded", {})
    return tmp_path / "jax" / "exported"


ARGS = ({"a": jnp.arange(3.0), "b": jnp.ones(2)}, jnp.linspace(0, 1, 3))


def test_exported_then_loaded_equals_the_plain_call(cache):
    plain = _fn(2.0)(*ARGS)
    first = _aot.call("t", _fn(2.0), ARGS, static="2.0")
    assert len(list(cache.glob("t-*.bin"))) == 1
    _aot._loaded.clear()  # as a new process would: read the program back from disk
    calls = []
    second = _aot.call("t", lambda *a: calls.append(1) or _fn(2.0)(*a), ARGS, static="2.0")
    assert calls == []  # not traced again
    for out in (first, second):
        assert set(out) == {"y", "n"}
        np.testing.assert_array_equal(out["y"], plain["y"])
        np.testing.assert_array_equal(out["n"], plain["n"])


def test_the_key_follows_statics_shapes_and_dtypes(cache):
    _aot.call("t", _fn(2.0), ARGS, static="2.0")
    out = _aot.call("t", _fn(3.0), ARGS, static="3.0")  # another static: another program
    np.testing.assert_array_equal(out["y"], _fn(3.0)(*ARGS)["y"])
    longer = (ARGS[0], jnp.linspace(0, 1, 4))
    with pytest.raises(TypeError):
        _fn(2.0)(*longer)  # a shape the function itself refuses is refused through the cache too
    with pytest.raises(TypeError):
        _aot.call("t", _fn(2.0), longer, static="2.0")
    f32 = jax.tree_util.tree_map(lambda a: a.astype(jnp.float32), ARGS)
    assert _aot.call("t", _fn(2.0), f32, static="2.0")["y"].dtype == jnp.float32
    assert len(list(cache.glob("t-*.bin"))) == 3


def test_a_corrupt_or_absent_cache_falls_back_to_the_plain_call(cache, monkeypatch):
    _aot.call("t", _fn(2.0), ARGS, static="2.0")
    for path in cache.glob("t-*.bin"):
        path.write_bytes(b"not a program")
    _aot._loaded.clear()
    np.testing.assert_array_equal(_aot.call("t", _fn(2.0), ARGS, static="2.0")["y"], _fn(2.0)(*ARGS)["y"])
    monkeypatch.setenv("DIFFGAIT_CACHE_DIR", "off")
    _aot._loaded.clear()
    calls = []
    _aot.call("t", lambda *a: calls.append(1) or _fn(2.0)(*a), ARGS, static="2.0")
    assert calls == [1]  # no cache: the plain call


def test_the_source_hash_covers_the_package():
    h = _aot.source_hash()
    assert len(h) == 64 and h == _aot.source_hash()
