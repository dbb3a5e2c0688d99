"""numba's compiled kernels go to a per-user cache folder, never into the installed package."""

import json
import os
import subprocess
import sys
from pathlib import Path

import crossdomain

PACKAGE = Path(crossdomain.__file__).parent

# compile one tiny cached kernel and report where numba put it
PROBE = """
import json, numpy as np
{first}
import crossdomain
from crossdomain.refine import _grid
_grid._morton(np.int64(1), np.int64(2), np.int64(3))
print(json.dumps({{"env": os.environ.get("NUMBA_CACHE_DIR"), "path": _grid._morton._cache._cache_path}}))
"""


def _probe(tmp_path, *, numba_first=False, numba_cache_dir=None):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env["HOME"] = str(tmp_path / "home")
    if numba_cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache_dir)
    first = "import os, numba" if numba_first else "import os"
    out = subprocess.run([sys.executable, "-c", PROBE.format(first=first)], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_kernels_cache_in_the_per_user_folder_created_on_demand(tmp_path):
    root = tmp_path / "xdg" / "crossdomain" / "numba"
    assert not root.exists()
    got = _probe(tmp_path)
    assert got["env"] == str(root)
    cache = Path(got["path"])
    assert root in cache.parents and PACKAGE not in cache.parents
    written = sorted(p.suffix for p in cache.iterdir())
    assert ".nbi" in written and ".nbc" in written


def test_numba_imported_first_still_uses_the_user_folder(tmp_path):
    got = _probe(tmp_path, numba_first=True)
    assert (tmp_path / "xdg" / "crossdomain" / "numba") in Path(got["path"]).parents


def test_a_user_numba_cache_dir_wins(tmp_path):
    mine = tmp_path / "mine"
    got = _probe(tmp_path, numba_cache_dir=mine)
    assert got["env"] == str(mine) and mine in Path(got["path"]).parents
    assert not (tmp_path / "xdg").exists()


def test_user_cache_dir_per_platform(tmp_path):
    from crossdomain._cache import user_cache_dir

    assert user_cache_dir({}, "linux") == Path.home() / ".cache" / "crossdomain" / "numba"
    assert user_cache_dir({"LOCALAPPDATA": str(tmp_path)}, "win32") == tmp_path / "crossdomain" / "numba"
    assert user_cache_dir({}, "darwin") == Path.home() / "Library" / "Caches" / "crossdomain" / "numba"
