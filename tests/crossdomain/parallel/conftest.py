"""A small survey on disk for the CLI tests of this folder: the small demo bridge, every photo
twice under another name (12 views), a rig file, the cloud and colour-threshold segmenters."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from crossdomain.io import write_cloud, write_image
from crossdomain.io.cameras import Rig, RigView, write_rig
from crossdomain.pipelines.bridge.demo import small_demo_config
from crossdomain.synthetic.bridge import make_bridge_scene

#: A colour-threshold segmenter (background, red, blue) that sleeps ``{sleep}`` s a photo, so a
#: run can be interrupted between views.
SEGMENTER = """
import time
import numpy as np

def segment(image):
    time.sleep({sleep})
    return (image[..., 0] > 110).astype(np.int32) + (image[..., 2] > 150).astype(np.int32)
"""


def _write_survey(d: Path, cloud_name: str, segmenters: dict[str, float]) -> Path:
    """Photos in ``d/photos``, ``d/rig.json``, the cloud as ``d/cloud_name`` and, per
    ``segmenters`` item ``(name, sleep_s)``, ``d/name.py`` with :data:`SEGMENTER`; returns ``d``."""
    scene = make_bridge_scene(small_demo_config().scene)
    (d / "photos").mkdir()
    views = []
    for i in range(2):
        for v in scene.views:
            write_image(d / "photos" / f"{i}_{v.name}.png", v.image)
            views.append(RigView(f"{i}_{v.name}.png", v.camera, v.cam_from_world))
    write_rig(d / "rig.json", Rig(tuple(views)))
    write_cloud(scene.cloud, d / cloud_name)
    for name, sleep in segmenters.items():
        (d / f"{name}.py").write_text(SEGMENTER.format(sleep=sleep))
    return d


@pytest.fixture(scope="session")
def write_survey():
    """:func:`_write_survey`, for the module-scoped survey fixtures."""
    return _write_survey


def _run_killing_a_worker(run):
    """``run(scheduler_address)`` on a LocalCluster of 2 single-thread worker processes while a
    thread SIGKILLs the first worker seen inside a view's task; returns ``(result, killed)``."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        pids = client.run(os.getpid)   # worker address -> process id
        killed = []

        def kill_a_busy_worker():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                busy = [w for w, keys in client.processing().items() if any("_view_task" in str(k) for k in keys)]
                if busy:
                    time.sleep(0.3)   # inside a view's segmentation
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                    return
                time.sleep(0.02)
        killer = threading.Thread(target=kill_a_busy_worker)
        killer.start()
        result = run(cluster.scheduler_address)
        killer.join()
    return result, killed


@pytest.fixture(scope="session")
def run_killing_a_worker():
    """:func:`_run_killing_a_worker`."""
    return _run_killing_a_worker


def _peak_growth(script: str, env: dict | None = None) -> float:
    """Bytes by which the peak RSS of ``script`` (run in a fresh interpreter) grew past the
    ``base_kib`` it prints, as its last line, next to ``peak_kib`` (JSON)."""
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True,
                          env=os.environ | (env or {}))
    assert done.returncode == 0, done.stderr[-2000:]
    rss = json.loads(done.stdout.strip().splitlines()[-1])
    grown = (rss["peak_kib"] - rss["base_kib"]) * 1024
    print(f"peak RSS grew by {grown / 2**20:.1f} MiB")
    return grown


@pytest.fixture(scope="session")
def peak_growth():
    """:func:`_peak_growth`."""
    return _peak_growth
