"""``crossdomain transfer --scheduler/--checkpoint`` as a user runs it: same file as one process, kill -9 resumes."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.transfer.votes import VoteTable

@pytest.fixture(scope="module")
def survey(tmp_path_factory, write_survey):
    # a segmenter slow enough (0.4 s a photo) for a run to be interrupted between views
    return write_survey(tmp_path_factory.mktemp("scale"), "cloud.ply", {"slow_seg": 0.4})


def _args(d, out, *extra):
    return ["transfer", "--cloud", str(d / "cloud.ply"), "--rig", str(d / "rig.json"), "--images", str(d / "photos"),
            "--segmenter", f"python:{d / 'slow_seg.py'}:segment", "--classes", "background,red,blue",
            "--out", str(out), "--no-progress", "--no-report", *extra]


@pytest.fixture(scope="module")
def single(survey, tmp_path_factory):
    out = tmp_path_factory.mktemp("single") / "labelled.ply"
    assert main(_args(survey, out)) == 0
    return out.read_bytes()


@pytest.mark.parametrize("extra", [["--scheduler", "threads", "--workers", "2"],
                                   ["--scheduler", "local", "--workers", "2", "--batch-size", "5"]])
def test_a_dask_run_writes_the_same_file_as_one_process(survey, single, tmp_path, extra):
    out = tmp_path / "labelled.ply"
    assert main(_args(survey, out, *extra)) == 0
    assert out.read_bytes() == single


def test_kill_9_mid_run_then_the_same_command_gives_the_same_file(survey, single, tmp_path):
    out, ck = tmp_path / "labelled.ply", tmp_path / "ck"
    args = _args(survey, out, "--checkpoint", str(ck), "--batch-size", "1")
    code = "import sys; from crossdomain.cli.main import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=os.environ.copy())
    try:
        deadline = time.monotonic() + 300
        done = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if (ck / "votes.npz").is_file():
                done = len(VoteTable.load(ck / "votes.npz").views_done)
                if done >= 3:
                    break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    done = len(VoteTable.load(ck / "votes.npz").views_done)
    assert 3 <= done < 12 and not out.exists()   # killed between views, nothing written yet
    assert main(args) == 0
    assert out.read_bytes() == single


def test_a_worker_killed_mid_run_changes_nothing(survey, single, tmp_path, run_killing_a_worker):
    out = tmp_path / "labelled.ply"
    rc, killed = run_killing_a_worker(lambda address: main(_args(survey, out, "--scheduler", address,
                                                                 "--batch-size", "12")))
    assert rc == 0
    assert killed and out.read_bytes() == single


def test_a_bad_scheduler_is_one_line_and_exit_2(survey, tmp_path, capsys):
    assert main(_args(survey, tmp_path / "x.ply", "--scheduler", "mpi://x")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--scheduler" in err and "tcp://HOST:PORT" in err
