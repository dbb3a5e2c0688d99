"""The example script and the notebook run end to end (small scenes), so they cannot rot."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bridge_example_script(tmp_path):
    spec = importlib.util.spec_from_file_location("bridge_from_photos", ROOT / "examples" / "bridge_from_photos.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scores = module.main(str(tmp_path / "out"), small=True)
    assert (tmp_path / "out" / "labelled.las").is_file() and (tmp_path / "out" / "pixel_rf.joblib").is_file()
    assert scores["region_growing"]["mean"]["recall"] > scores["projected"]["mean"]["recall"] + 0.1


def test_bridge_notebook_executes(monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("CROSSDOMAIN_NOTEBOOK_SMALL", "1")
    nb = nbformat.read(ROOT / "docs" / "notebooks" / "bridge_workflow.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}).execute()
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert len(images) >= 4
