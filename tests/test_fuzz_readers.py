"""Damaged files for every reader of models, checkpoints and bundles, generated here: each must be refused with the
project's `FileFormatError` naming the file (never BadZipFile, JSONDecodeError, AttributeError, a flax error or an
allocation the file asks for), and no reader may write anything."""

import collections
import io
import json
import pathlib
import shutil
import zipfile

import numpy as np
import pytest

from dfm_jax import readers
from dfm_jax import representation as rep
from dfm_jax.inference import bundle as bundle_lib
from dfm_jax.experiments import untrained
from dfm_jax.learning import policy as policy_lib
from dfm_jax.learning.config import DanceEnvConfig

RNG = np.random.default_rng(39)
TRIED = collections.Counter()  # kind -> cases; every case that returns is one refused cleanly.


def _members(path: pathlib.Path) -> dict[str, bytes]:
  with zipfile.ZipFile(path) as z:
    return {i.filename: z.read(i) for i in z.infolist()}


def _write_members(path: pathlib.Path, members: dict[str, bytes], compress: int = zipfile.ZIP_STORED) -> None:
  with zipfile.ZipFile(path, "w", compress) as z:
    for name, data in members.items():
      z.writestr(name, data)


def _npy(a: np.ndarray) -> bytes:
  buf = io.BytesIO()
  np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
  return buf.getvalue()


def _data_offsets(path: pathlib.Path) -> dict[str, tuple[int, int]]:
  """(start, size) in the file of each stored member's bytes (savez stores them uncompressed)."""
  raw = path.read_bytes()
  out = {}
  with zipfile.ZipFile(path) as z:
    for info in z.infolist():
      h = info.header_offset
      name_len, extra_len = int.from_bytes(raw[h + 26:h + 28], "little"), int.from_bytes(raw[h + 28:h + 30], "little")
      out[info.filename] = (h + 30 + name_len + extra_len, info.compress_size)
  return out


def npz_corruptions(good: pathlib.Path, arrays: dict[str, np.ndarray], kernel: str, extra_kinds=()):
  """(kind, bytes) of damaged versions of the .npz `good`; `kernel` names a non-square array entry to reshape."""
  raw = good.read_bytes()
  for frac in (0.0, 0.1, 0.5, 0.9, 0.999):
    yield "truncated", raw[:int(len(raw) * frac)]
  yield "not_a_zip", b"\x93NUMPY not a zip" + RNG.bytes(200)
  yield "json_instead_of_npz", b'{"header": 1}'
  offsets = _data_offsets(good)
  for name in RNG.choice(sorted(offsets), size=min(6, len(offsets)), replace=False):
    start, size = offsets[name]
    for where in (start + 3, start + size // 2, start + size - 1):  # In the magic, the header or the data.
      flipped = bytearray(raw)
      flipped[where] ^= 1 << int(RNG.integers(8))
      yield "bit_flip_in_member", bytes(flipped)
  members = _members(good)
  some = sorted(members)[len(members) // 2]
  yield "npy_header_destroyed", _zip({**members, some: RNG.bytes(64) + members[some][128:]})
  yield "npy_header_garbage_magic", _zip({**members, some: b"\x93NUMPY\x09\x09" + members[some][8:]})
  yield "npy_header_huge_shape", _zip({**members, some: _huge_header()})
  yield "npy_object_dtype", _zip({**members, some: _object_member()})
  yield "member_missing", _zip({k: v for k, v in members.items() if k != f"{kernel}.npy"})
  k = arrays[kernel]
  yield "kernel_reshaped", _zip({**members, f"{kernel}.npy": _npy(k.reshape(k.shape[::-1]))})
  yield "kernel_transposed_extra_dim", _zip({**members, f"{kernel}.npy": _npy(k[None])})
  yield "kernel_wrong_dtype", _zip({**members, f"{kernel}.npy": _npy(np.full(k.shape, "x"))})
  for name in sorted(arrays)[:40]:
    a = arrays[name]
    if a.dtype.kind == "f" and a.size:
      bad = a.copy()
      bad.flat[int(RNG.integers(a.size))] = RNG.choice([np.nan, np.inf, -np.inf])
      yield "non_finite_array", _zip({**members, f"{name}.npy": _npy(bad)})
  yield from extra_kinds


def _zip(members: dict[str, bytes]) -> bytes:
  buf = io.BytesIO()
  with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
    for name, data in members.items():
      z.writestr(name, data)
  return buf.getvalue()


def _huge_header() -> bytes:
  """A valid .npy header declaring 8 TB of float64, followed by 16 bytes."""
  buf = io.BytesIO()
  np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
  return buf.getvalue() + b"\0" * 16


def _object_member() -> bytes:
  buf = io.BytesIO()
  np.lib.format.write_array(buf, np.array([1, "a"], dtype=object), allow_pickle=True)
  return buf.getvalue()


def _snapshot(root: pathlib.Path) -> dict[str, bytes]:
  return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _refused(load, path: pathlib.Path, root: pathlib.Path, kind: str) -> None:
  before = _snapshot(root)
  with pytest.raises(readers.FileFormatError) as err:
    load()
  assert str(path) in str(err.value), (kind, str(err.value))
  assert _snapshot(root) == before, f"{kind}: the reader wrote something"
  TRIED[kind] += 1


# --- Controller bundles ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_bundle(tmp_path_factory):
  b, _, _ = untrained.tiny_bundle(dances=("head_bob",))
  path = bundle_lib.save_bundle(b, tmp_path_factory.mktemp("bundle") / "good.npz")
  return path, readers.load_npz(path)


def _header_edits(header: dict):
  def edit(fn):
    h = json.loads(json.dumps(header))
    fn(h)
    return h
  yield "header_format_version_string", edit(lambda h: h.update(format_version="1"))
  yield "header_joint_names_short", edit(lambda h: h.update(joint_names=h["joint_names"][:5]))
  yield "header_pae_window_string", edit(lambda h: h["pae"].update(window="100"))
  yield "header_dances_int_where_list", edit(lambda h: h.update(dances=3))
  yield "header_loop_string", edit(lambda h: h["dances"][0].update(loop="False"))
  yield "header_num_layers_huge", edit(lambda h: h["policy"].update(num_layers=10**9))
  yield "header_missing_key", edit(lambda h: h.pop("pae"))
  yield "header_pae_int_where_object", edit(lambda h: h.update(pae=3))
  yield "header_ctrl_dt_nan", edit(lambda h: h.update(ctrl_dt=float("nan")))
  yield "header_joint_lower_strings", edit(lambda h: h.update(joint_lower=["a"] * 14))
  yield "header_action_mode_unknown", edit(lambda h: h.update(action_mode="torque"))
  yield "header_pae_channels_mismatch", edit(lambda h: h["pae"].update(channels=h["pae"]["channels"] + 1))


def test_damaged_bundles_are_refused_naming_the_file(good_bundle, tmp_path):
  good, arrays = good_bundle
  header = json.loads(str(arrays["header"]))
  members = _members(good)
  extra = [("header_not_json", _zip({**members, "header.npy": _npy(np.asarray("{not json"))})),
           ("header_truncated_json", _zip({**members, "header.npy": _npy(np.asarray(str(arrays["header"])[:50]))})),
           ("header_a_number", _zip({**members, "header.npy": _npy(np.asarray(3.0))})),
           ("header_missing", _zip({k: v for k, v in members.items() if k != "header.npy"}))]
  extra += [(kind, _zip({**members, "header.npy": _npy(np.asarray(json.dumps(h)))})) for kind, h in
            _header_edits(header)]
  extra.append(("dance_too_short", _zip({**members, "dance/0/qpos.npy": _npy(arrays["dance/0/qpos"][:1]),
                                         "dance/0/qvel.npy": _npy(arrays["dance/0/qvel"][:1])})))
  path = tmp_path / "bad.npz"
  for i, (kind, data) in enumerate(npz_corruptions(good, arrays, "policy/kernel/0", extra)):
    path.write_bytes(data)
    _refused(lambda: bundle_lib.load_bundle(path), path, tmp_path, kind)
  assert len(bundle_lib.load_bundle(good).dances) == 1  # The good one still loads.


def test_npz_members_larger_than_the_limit_are_refused_before_reading(tmp_path):
  """A small compressed file that unpacks to much more than the limit (a zip bomb) is refused from its directory."""
  path = tmp_path / "bomb.npz"
  _write_members(path, {"a.npy": _npy(np.zeros(8 << 20, np.uint8))}, zipfile.ZIP_DEFLATED)
  assert path.stat().st_size < 100_000
  _refused(lambda: readers.load_npz(path, max_bytes=1 << 20), path, tmp_path, "zip_bomb")


# --- PAE model folders -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_models(tmp_path_factory):
  root = tmp_path_factory.mktemp("models")
  model = untrained.tiny_pae(window=16, hidden=(8,), channels=4)
  return model, rep.save_model(model, root / "npz", format="npz"), rep.save_model(model, root / "orbax")


def _config_edits(meta: dict):
  def edit(fn):
    m = json.loads(json.dumps(meta))
    fn(m)
    return json.dumps(m).encode()
  yield "config_not_json", b"{'format': npz"
  yield "config_truncated", json.dumps(meta).encode()[:40]
  yield "config_empty", b""
  yield "config_not_utf8", b'{"format": "\xff\xfe"}'
  yield "config_a_list", b"[1, 2]"
  yield "config_hidden_int", edit(lambda m: m["config"].update(hidden=3))
  yield "config_window_string", edit(lambda m: m["config"].update(window="16"))
  yield "config_window_odd", edit(lambda m: m["config"].update(window=15))
  yield "config_learning_rate_nan", edit(lambda m: m["config"].update(learning_rate=float("nan")))
  yield "config_unknown_field", edit(lambda m: m["config"].update(windowz=16))
  yield "config_format_unknown", edit(lambda m: m.update(format="pickle"))
  yield "config_format_int", edit(lambda m: m.update(format=1))
  yield "config_missing", edit(lambda m: m.pop("config"))
  yield "config_config_a_list", edit(lambda m: m.update(config=[16]))
  yield "config_channels_mismatch", edit(lambda m: m["config"].update(channels=5))
  yield "config_bool_for_int", edit(lambda m: m["config"].update(channels=True))


def test_damaged_pae_model_folders_are_refused_naming_the_file(good_models, tmp_path):
  model, npz_dir, orbax_dir = good_models
  folder = tmp_path / "model"
  shutil.copytree(npz_dir, folder)
  meta = json.loads((npz_dir / "config.json").read_text())
  for kind, data in _config_edits(meta):
    (folder / "config.json").write_bytes(data)
    # A config that no longer fits its arrays is named at the first array that does not fit.
    named = folder / ("model.npz" if kind == "config_channels_mismatch" else "config.json")
    _refused(lambda: rep.load_model(folder), named, tmp_path, kind)
  shutil.copy(npz_dir / "config.json", folder / "config.json")
  arrays = readers.load_npz(npz_dir / "model.npz")
  extra = [("entry_not_in_network", _zip({**_members(npz_dir / "model.npz"), "variables/params/x.npy":
                                          _npy(np.zeros(3, np.float32))})),
           ("state_std_zero", _zip({**_members(npz_dir / "model.npz"), "state_std.npy":
                                    _npy(np.zeros(14, np.float32))}))]
  for kind, data in npz_corruptions(npz_dir / "model.npz", arrays, "variables/params/encoder/Conv_0/kernel", extra):
    (folder / "model.npz").write_bytes(data)
    _refused(lambda: rep.load_model(folder), folder / "model.npz", tmp_path, "model_" + kind)
  assert rep.load_model(npz_dir).config == model.config


def test_reshaped_orbax_kernel_is_refused_at_load(good_models, tmp_path):
  """The kernel reshaped in a re-saved orbax checkpoint: refused by load_model naming the checkpoint, not by flax
  at the first decode."""
  model, _, orbax_dir = good_models
  params = model.variables["params"]
  kernel = np.asarray(params["decoder"]["Conv_0"]["kernel"])
  bad_params = {**params, "decoder": {**params["decoder"], "Conv_0": {**params["decoder"]["Conv_0"],
                                                                         "kernel": kernel.reshape(kernel.shape[::-1])}}}
  bad = rep.save_model(model.replace(variables={**model.variables, "params": bad_params}), tmp_path / "reshaped")
  _refused(lambda: rep.load_model(bad), bad / "variables", tmp_path, "orbax_kernel_reshaped")
  broken = tmp_path / "broken"
  shutil.copytree(orbax_dir, broken)
  for f in sorted((broken / "variables").rglob("*")):
    if f.is_file() and f.stat().st_size > 0:
      f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
  _refused(lambda: rep.load_model(broken), broken / "variables", tmp_path, "orbax_files_truncated")


# --- Policy folders ----------------------------------------------------------------------------------------------


def test_damaged_policy_folder_json_is_refused_naming_the_file(tmp_path):
  folder = tmp_path / "policy"
  folder.mkdir()
  good = {policy_lib.META_FILE: {"step": 1}, "ppo_network_config.json": {"network_factory_kwargs": {}},
          policy_lib.ENV_CONFIG_FILE: DanceEnvConfig().to_json()}
  damaged = {"json_not_json": lambda t: b"{not json", "json_truncated": lambda t: t[:len(t) // 2],
             "json_empty": lambda t: b"", "json_a_list": lambda t: b"[]", "json_not_utf8": lambda t: b"\xff" + t}
  for name in good:
    for kind, damage in damaged.items():
      for n, doc in good.items():
        (folder / n).write_text(json.dumps(doc))
      (folder / name).write_bytes(damage(json.dumps(good[name]).encode()))
      _refused(lambda: policy_lib.load_policy(folder), folder / name, tmp_path, "policy_" + kind)
  for n, doc in good.items():
    (folder / n).write_text(json.dumps(doc))
  (folder / policy_lib.ENV_CONFIG_FILE).write_text(json.dumps({**good[policy_lib.ENV_CONFIG_FILE], "nope": 1}))
  with pytest.raises(ValueError, match=policy_lib.ENV_CONFIG_FILE):
    policy_lib.load_policy(folder)


def test_zz_report_counts():
  """The figures for RESULTS: kinds and cases tried, all refused cleanly (the tests above fail otherwise)."""
  print(f"\nfuzz readers: {len(TRIED)} kinds, {sum(TRIED.values())} cases, all refused with FileFormatError: "
        + ", ".join(f"{k} {v}" for k, v in sorted(TRIED.items())))
  assert len(TRIED) >= 20
