"""LeRobot's own dataset reader (`LeRobotDataset` from the `lerobot-dataset` package) for the
export tests, opened offline with its caches in a temporary folder.

One accommodation, and why: `lerobot_dataset` imports torchvision at module level (for video
decoding, which a dataset without video never reaches). PyPI's torchvision is built against
PyPI's CUDA torch; beside this project's CPU torch its compiled operators do not load, and its
import then stops where it registers fake kernels for `torchvision::nms` and `::qnms`. Where
(and only where) the compiled operators fail to load, those two schemas are declared first so
that the real torchvision package imports; calling nms would still fail, and nothing here
does. A torchvision whose operators load is used untouched.
"""

from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import tempfile
from pathlib import Path

import pytest

_KEEP: list = []  # the schema library must outlive the import


def _torchvision_importable() -> None:
    import torch

    spec = importlib.util.find_spec("torchvision")
    if spec is None or spec.origin is None:
        pytest.skip("torchvision is not installed (lerobot-dataset imports it)")
    compiled = next(Path(spec.origin).parent.glob("_C*.so"), None)
    try:
        if compiled is not None:
            torch.ops.load_library(str(compiled))
            return
    except OSError:
        pass
    if not hasattr(torch.ops.torchvision, "nms"):
        lib = torch.library.Library("torchvision", "DEF")
        lib.define("nms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
        lib.define("qnms(Tensor qdets, Tensor scores, float iou_threshold) -> Tensor")
        _KEEP.append(lib)


def lerobot_dataset_class():
    """`LeRobotDataset`, importable offline; skips where the export extra is missing."""
    pytest.importorskip("ledataset", reason="the export extra (lerobot-dataset) is missing")
    if "datasets" not in __import__("sys").modules:
        cache = tempfile.mkdtemp(prefix="dexemg-hf-")
        atexit.register(shutil.rmtree, cache, True)
        os.environ.setdefault("HF_HOME", cache)
        os.environ.setdefault("HF_DATASETS_CACHE", os.path.join(cache, "datasets"))
    os.environ["HF_HUB_OFFLINE"] = "1"
    _torchvision_importable()
    from ledataset.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset
