"""examples/quickstart.ipynb runs from top to bottom on a fresh kernel (nbclient), so that
the notebook cannot fall behind the code it shows."""

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "quickstart.ipynb"


def _text(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream")


@pytest.mark.slow
def test_the_quickstart_notebook_runs_and_shows_what_it_says(tmp_path, monkeypatch):
    for var in ("JUPYTER_RUNTIME_DIR", "JUPYTER_DATA_DIR", "JUPYTER_CONFIG_DIR", "IPYTHONDIR"):
        monkeypatch.setenv(var, str(tmp_path / var.lower()))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "clear outputs"
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # a cell that raises fails here, with its traceback
    code = [c for c in nb.cells if c.cell_type == "code"]
    images = [c for c in code if any("image/png" in o.get("data", {}) for o in c.outputs)]
    assert len(images) == 2  # the BEV and the prediction strip
    text = "\n".join(_text(c) for c in code)
    assert re.search(r"observation of agent_\d+ \(8, 64, 64\) uint8", text)
    size = int(re.search(r"-> (\d+) bytes", text).group(1))
    assert 100 < size < 5000  # z, h of the smoke model, waypoints and a 64-byte signature
    assert "decoded and verified" in text
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1 and (runs[0] / "model.pt").is_file()
    assert (runs[0] / "prediction_example.npz").is_file()
