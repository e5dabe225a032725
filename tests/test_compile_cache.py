"""The entry points' persistent compilation cache: a default folder unless the user or the tests chose one."""

import jax
import pytest

from dfm_jax.experiments import compile_cache


@pytest.fixture
def unset_cache_dir(monkeypatch):
  """No cache folder chosen anywhere (conftest chose one for the tests; it is put back afterwards)."""
  chosen = jax.config.jax_compilation_cache_dir
  monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
  jax.config.update("jax_compilation_cache_dir", None)
  yield monkeypatch
  jax.config.update("jax_compilation_cache_dir", chosen)


def test_enable_caches_under_xdg_cache_home(unset_cache_dir, tmp_path):
  unset_cache_dir.setenv("XDG_CACHE_HOME", str(tmp_path))
  compile_cache.enable()
  assert jax.config.jax_compilation_cache_dir == str(tmp_path / "dfm_jax" / "jax")


@pytest.mark.parametrize("user_choice", ["/somewhere/else", ""])  # "" turns JAX's cache off
def test_enable_keeps_the_users_choice(unset_cache_dir, user_choice):
  unset_cache_dir.setenv("JAX_COMPILATION_CACHE_DIR", user_choice)
  compile_cache.enable()
  assert jax.config.jax_compilation_cache_dir is None


def test_enable_keeps_a_folder_set_in_jax_config(unset_cache_dir, tmp_path):
  jax.config.update("jax_compilation_cache_dir", str(tmp_path))
  compile_cache.enable()
  assert jax.config.jax_compilation_cache_dir == str(tmp_path)
