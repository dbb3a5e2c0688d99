"""Where numba keeps the compiled kernels: a per-user cache folder, never the installed package.

numba's default (``cache=True``) writes ``.nbi`` / ``.nbc`` files into the ``__pycache__`` folder
beside each source file, i.e. into ``site-packages/crossdomain``. pip does not know these files:
an uninstall leaves the folder behind, and that leftover namespace folder then shadows an
editable install (``ImportError: cannot import name '__version__'``). ``import crossdomain``
therefore points numba's ``NUMBA_CACHE_DIR`` at a per-user folder, unless the user set it. numba
creates the folder on demand (keyed by each source file's path, so several checkouts or
versions never share an entry) and falls back to its own locations when it cannot write there.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def user_cache_dir(environ: dict | None = None, platform: str | None = None) -> Path:
    """The per-user folder for crossdomain's numba cache (not created here).

    ``$XDG_CACHE_HOME/crossdomain/numba`` (default ``~/.cache``) on Linux and other POSIX systems,
    ``~/Library/Caches/crossdomain/numba`` on macOS, ``%LOCALAPPDATA%\\crossdomain\\numba`` on
    Windows.

    Examples
    --------
    >>> user_cache_dir({"XDG_CACHE_HOME": "/tmp/c"}, "linux").as_posix()
    '/tmp/c/crossdomain/numba'
    """
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat.startswith("win"):
        base = Path(env.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif plat == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(env.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "crossdomain" / "numba"


def use_user_numba_cache() -> str:
    """Point numba's cache at :func:`user_cache_dir` unless ``NUMBA_CACHE_DIR`` is already set;
    returns the folder in use. Safe to call before or after numba is imported (numba reads the
    variable when it is imported; a kernel module picks its cache folder when it is imported)."""
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if not chosen:
        chosen = str(user_cache_dir())
        os.environ["NUMBA_CACHE_DIR"] = chosen
        config = sys.modules.get("numba.core.config")
        if config is not None and not config.CACHE_DIR:  # numba was imported first
            config.CACHE_DIR = chosen
    return chosen
