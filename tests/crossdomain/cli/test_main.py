"""The package and its command: fast import, help, version, one-line errors."""

import json
import subprocess
import sys

import crossdomain
from crossdomain.cli.main import SUBCOMMANDS, main


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", f"{code}\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_import_and_help_load_neither_torch_nor_open3d():
    for code in ("import crossdomain", "import crossdomain.io, crossdomain.geometry, crossdomain.segmenters",
                 "from crossdomain.cli.main import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"):
        loaded = _modules_after(code)
        heavy = {m for m in loaded if m.split(".")[0] in ("torch", "torchvision", "open3d", "pycolmap", "laspy")}
        assert not heavy, (code, sorted(heavy)[:5])


def test_help_lists_every_subcommand_and_version(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out
    assert main(["--version"]) == 0
    assert crossdomain.__version__ in capsys.readouterr().out


def test_every_subcommand_has_help(capsys):
    for name in SUBCOMMANDS:
        assert main([name, "--help"]) == 0, name
        assert "Usage" in capsys.readouterr().out


def test_unknown_command_and_bad_option_are_one_line_exit_2(capsys):
    assert main(["frobnicate"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frobnicate" in err[0]
    assert main(["transfer", "--cloud"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_console_script_exit_code(tmp_path):
    bad = tmp_path / "x.unknown"
    bad.write_text("1 2 3\n")
    proc = subprocess.run([sys.executable, "-m", "crossdomain.cli.main", "info", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "x.unknown" in proc.stderr


def test_public_api_names():
    for name in ("read_cloud", "write_cloud", "PointCloud", "Rigid3", "PinholeCamera", "OrthographicCamera",
                 "zbuffer", "visible", "ClassMap"):
        assert getattr(crossdomain, name) is not None
