"""load_weights: safetensors preferred, torch.load(weights_only=True), opt-in pickle, SHA-256."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest

torch = pytest.importorskip("torch")
safetensors_torch = pytest.importorskip("safetensors.torch")

from anyimagenav.backends.weights import load_weights, resolve_weights_file, sha256_of  # noqa: E402
from anyimagenav.errors import BackendError, ConfigError  # noqa: E402


class NotATensor:
    """A class that torch.load(weights_only=True) refuses to unpickle."""

    def __init__(self) -> None:
        self.note = "arbitrary object"


def state():
    return {"layer.weight": torch.arange(6.0).reshape(2, 3), "layer.bias": torch.ones(2)}


def assert_same(got, want):
    assert set(got) == set(want)
    for k in want:
        assert torch.equal(got[k], want[k])


def test_safetensors_round_trip_and_sha256(tmp_path):
    path = tmp_path / "model.safetensors"
    safetensors_torch.save_file(state(), str(path))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert sha256_of(path) == digest
    assert_same(load_weights(path, sha256=digest.upper()), state())
    with pytest.raises(ConfigError, match="SHA-256 mismatch"):
        load_weights(path, sha256="0" * 64)


def test_torch_checkpoint_weights_only(tmp_path):
    plain = tmp_path / "plain.pt"
    torch.save(state(), plain)
    assert_same(load_weights(plain), state())
    nested = tmp_path / "nested.pth"
    torch.save({"epoch": 3, "state_dict": state()}, nested)
    assert_same(load_weights(nested), state())


def test_unsafe_pickle_is_refused_unless_opted_in(tmp_path):
    path = tmp_path / "unsafe.bin"
    torch.save({"model": state(), "extra": NotATensor()}, path)
    with pytest.raises(BackendError, match="allow_pickle=True") as err:
        load_weights(path)
    assert "weights_only=True" in str(err.value)
    assert_same(load_weights(path, allow_pickle=True), state())


def test_directory_resolution(tmp_path):
    with pytest.raises(ConfigError, match="nothing is downloaded"):
        load_weights(tmp_path / "missing.safetensors")
    with pytest.raises(ConfigError, match="no weight file"):
        resolve_weights_file(tmp_path)
    torch.save(state(), tmp_path / "pytorch_model.bin")
    assert resolve_weights_file(tmp_path).name == "pytorch_model.bin"
    safetensors_torch.save_file(state(), str(tmp_path / "weights.safetensors"))
    assert resolve_weights_file(tmp_path).name == "weights.safetensors"  # safetensors first
    safetensors_torch.save_file(state(), str(tmp_path / "other.safetensors"))
    with pytest.raises(ConfigError, match="several weight files"):
        resolve_weights_file(tmp_path)
    safetensors_torch.save_file(state(), str(tmp_path / "model.safetensors"))
    assert resolve_weights_file(tmp_path).name == "model.safetensors"
    assert_same(load_weights(tmp_path), state())


def test_bad_files(tmp_path):
    weird = tmp_path / "weights.npz"
    weird.write_bytes(b"not weights")
    with pytest.raises(ConfigError, match="unknown type"):
        load_weights(weird)
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"\x00" * 16)
    with pytest.raises(BackendError, match="could not read"):
        load_weights(broken)
    odd = tmp_path / "list.pt"
    torch.save([1, 2, 3], odd)
    with pytest.raises(BackendError, match="no state dict"):
        load_weights(odd)


def test_adapter_modules_import_nothing_heavy():
    code = (
        "import sys\n"
        "import anyimagenav.backends.weights, anyimagenav.backends._torch\n"
        "import anyimagenav.backends.features.efficientnet, anyimagenav.backends.features.dinov2\n"
        "import anyimagenav.backends.features.clip, anyimagenav.backends.geometry.da3\n"
        "import anyimagenav.backends.geometry.vggt, anyimagenav.backends.geometry.pi3\n"
        "heavy = [m for m in ('torch', 'transformers', 'safetensors', 'depth_anything_3',\n"
        "         'efficientnet_lite_pytorch', 'cv2', 'open3d') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
