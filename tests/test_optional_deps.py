"""The optional libraries the default install promises load from what pip installed (zoo/_optional.py),
and an unloadable one ends in one line naming the extra to install."""
import subprocess
import sys
import warnings

import numpy as np
import pytest

from zoo import _optional
from zoo._optional import MissingDependency, import_open3d, import_optional
from zoo.errors import ConfigError
from zoo.tog import viewplan
from zoo.tog.viewplan import AffordanceVP, dbscan_labels

# what `make` installs: pip install -e ".[dev,sim,export,3d]"
PROMISED = ("open3d", "pybullet", "onnxruntime", "onnx", "sklearn")

LOAD = """
import sys
from zoo._optional import MissingDependency, import_optional
try:
    mod = import_optional(sys.argv[1])
except MissingDependency as err:
    print(err, file=sys.stderr)
    sys.exit(3)
print(mod.__name__)
"""


@pytest.mark.parametrize("name", PROMISED)
def test_promised_optional_dependency_loads_in_a_fresh_process(name):
    # a fresh interpreter: nothing imported before, as for a user's first command
    res = subprocess.run([sys.executable, "-c", LOAD, name], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"{name} does not load from the default install: {res.stderr.strip()}"
    assert res.stdout.strip() == name


def test_open3d_loads_without_a_system_libusb():
    # on a machine with no libusb-1.0 (a fresh Debian), open3d must still load: libusb-package's copy
    code = ("import ctypes\n"
            "try:\n    ctypes.CDLL('libusb-1.0.so.0'); print('system')\nexcept OSError:\n    print('none')\n"
            "from zoo._optional import import_open3d\n"
            "import numpy as np\n"
            "o3d = import_open3d()\n"
            "pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.zeros((3, 3))))\n"
            "print(len(pc.points))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr.strip().splitlines()[-1:]
    assert res.stdout.split()[1] == "3"


@pytest.fixture
def no_open3d(monkeypatch):
    """open3d made unloadable in this process (as on a machine whose open3d cannot find its libraries)."""
    monkeypatch.setitem(sys.modules, "open3d", None)           # `import open3d` raises ImportError
    monkeypatch.setattr(_optional, "_failures", {})
    monkeypatch.setattr(viewplan, "_auto_backend", [])


def test_unloadable_open3d_is_one_line_naming_the_extra(no_open3d):
    with pytest.raises(MissingDependency) as exc:
        import_open3d()
    msg = str(exc.value)
    assert "\n" not in msg and "open3d" in msg and "pip install -e '.[3d]'" in msg
    with pytest.raises(MissingDependency):          # remembered: the same answer, no second attempt
        import_optional("open3d")


def test_forced_open3d_backend_names_the_config_key(no_open3d):
    with pytest.raises(ConfigError) as exc:
        AffordanceVP(cluster_backend="open3d")
    assert exc.value.key == "planner.cluster_backend"
    assert "sklearn" in str(exc.value) and "'.[3d]'" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ConfigError) as exc:
        dbscan_labels(np.zeros((5, 3)), 0.1, 2, "open3d")
    assert exc.value.key == "planner.cluster_backend"


def _two_blob_plan(**kw):
    rng = np.random.default_rng(0)
    p = rng.normal(size=(800, 3))
    pts = p / np.linalg.norm(p, axis=1, keepdims=True) * 0.05
    aff = np.exp(-((pts - pts[np.argmax(pts[:, 0])]) ** 2).sum(1) / (2 * 0.015 ** 2))
    return AffordanceVP(**kw).plan(pts, aff)


def test_default_backend_falls_back_to_sklearn_once_and_plans_the_same(no_open3d):
    with pytest.warns(UserWarning, match="scikit-learn") as rec:
        pose, det = _two_blob_plan()
    assert sum("scikit-learn" in str(w.message) for w in rec) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")                   # said once per process, not per call
        pose2, _ = _two_blob_plan()
    np.testing.assert_allclose(pose, pose2)
    assert viewplan._auto_backend == ["sklearn"]
    ref, _ = _two_blob_plan(cluster_backend="sklearn")
    np.testing.assert_allclose(pose, ref)


def test_default_backend_uses_open3d_when_it_loads(monkeypatch):
    monkeypatch.setattr(viewplan, "_auto_backend", [])
    pose, det = _two_blob_plan()
    assert viewplan._auto_backend == ["open3d"]
    ref, _ = _two_blob_plan(cluster_backend="sklearn")
    np.testing.assert_allclose(pose, ref, atol=1e-9)
