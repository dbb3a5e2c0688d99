import pytest

from crossdomain.pipelines.bridge.demo import run_demo, small_demo_config


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """The small demo's run folder (outputs + run.json), made once for the report tests."""
    out = tmp_path_factory.mktemp("report") / "run"
    return run_demo(out, config=small_demo_config(), progress=False, say=lambda s: None).out_dir
