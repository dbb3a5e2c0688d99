"""The demo compiles each of its kernels once: one type specialisation per kernel, no parfors."""

import json
import subprocess
import sys

# run the warm-up and the small demo in a fresh interpreter (other tests may have compiled
# kernels for other types in this one), then list every crossdomain kernel with its signatures
PROBE = """
import json, sys, tempfile
import numba
from numba.core.registry import CPUDispatcher
from crossdomain.pipelines.bridge.demo import _warm_up, run_demo, small_demo_config
_warm_up(small_demo_config())  # what the warm-up child compiles must be what the demo then runs
run_demo(tempfile.mkdtemp() + "/demo", config=small_demo_config(), progress=False, say=lambda s: None)
kernels = {}
for name, module in list(sys.modules.items()):
    if name.startswith("crossdomain"):
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.signatures:
                kernels[name + "." + attr] = {"signatures": [str(s) for s in value.signatures],
                                              "parallel": bool(value.targetoptions.get("parallel"))}
print(json.dumps(kernels))
"""

#: Kernels the demo runs on several element types by design (one output array per feature).
PER_DTYPE = {"crossdomain.refine._grid._scatter_range": 3, "crossdomain.refine._grid._scatter_rows_range": 2}


def test_each_demo_kernel_compiles_one_specialisation_without_parfors():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    kernels = json.loads(out.stdout.strip().splitlines()[-1])
    assert "crossdomain.refine._knn._knn_cells" in kernels  # the probe saw the demo's kernels
    assert "crossdomain.geometry._zkernels._scatter_keys_range" in kernels
    many = {name: k["signatures"] for name, k in kernels.items() if len(k["signatures"]) > PER_DTYPE.get(name, 1)}
    assert many == {}
    for name, count in PER_DTYPE.items():  # the per-dtype ones differ in the dtype only
        sigs = kernels[name]["signatures"]
        assert len(sigs) == count and len({s.replace("float32", "T").replace("float64", "T").replace("int32", "T")
                                            .replace("bool", "T") for s in sigs}) == 1
    assert [name for name, k in kernels.items() if k["parallel"]] == []
