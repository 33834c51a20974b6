"""docs/examples/quickstart.ipynb: committed without outputs, and it runs in a real
Jupyter kernel (nbclient + ipykernel) to the numbers of the run it makes."""

from __future__ import annotations

import json
import re

import pytest

from helpers import REPO

NOTEBOOK = REPO / "docs" / "examples" / "quickstart.ipynb"


def _code_cells(nb) -> list:
    return [c for c in nb["cells"] if c["cell_type"] == "code"]


def test_notebook_is_committed_without_outputs():
    nb = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    cells = _code_cells(nb)
    assert len(cells) >= 5
    for c in cells:
        assert c["outputs"] == [] and c["execution_count"] is None, "".join(c["source"])


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """The notebook run in a fresh kernel; its temporary folder inside a pytest one."""
    for name in ("nbclient", "nbformat", "ipykernel"):
        try:
            __import__(name)
        except ImportError:
            pytest.skip(f"running the notebook needs {name}: pip install '.[test]'")
    import nbformat
    from nbclient import NotebookClient

    tmp = tmp_path_factory.mktemp("notebook")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    mp = pytest.MonkeyPatch()
    mp.setenv("TMPDIR", str(tmp))  # the kernel's tempfile.mkdtemp() lands here
    try:
        # raises CellExecutionError, naming the cell, where one fails
        NotebookClient(
            nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp)}}
        ).execute()
    finally:
        mp.undo()
    return nb, tmp


def _outputs(cell, kind: str) -> list[str]:
    """The text of a cell's outputs of MIME type ``kind`` (``text/plain`` also from
    print)."""
    out = []
    for o in cell["outputs"]:
        if o["output_type"] == "stream" and kind == "text/plain":
            out.append(o["text"])
        elif o["output_type"] in ("execute_result", "display_data") and kind in o["data"]:
            out.append(o["data"][kind])
    return out


def test_notebook_runs_and_shows_the_run(executed):
    import fibernet

    nb, tmp = executed
    cells = _code_cells(nb)
    assert not [o for c in cells for o in c["outputs"] if o["output_type"] == "error"]
    files = list(tmp.glob("fibernet-*/tiny.h5"))
    assert len(files) == 1, files
    res = fibernet.load(files[0])
    assert res.complete

    def cell(text: str):
        return next(c for c in cells if text in c["source"])

    # the Run as an HTML table of its summary, the final numbers of this run in it
    table = "".join(_outputs(cell("res = fibernet.load(out)"), "text/html"))
    assert table.startswith("<table") and f"<td style='text-align:left'>{res.seed}</td>" in table
    assert f"{int(res['nodes'][-1])}</td>" in table
    # both figures drawn as pictures
    assert _outputs(cell("res.plot("), "image/png")
    assert _outputs(cell("snap.plot("), "image/png")
    assert "<table" in "".join(_outputs(cell("snap.to_pandas()"), "text/html"))
    # the last cell's numbers are the run's
    text = "".join(_outputs(cells[-1], "text/plain"))
    sigma = re.search(r"final sigma_c = ([-0-9.e]+)", text)
    nodes = re.search(r"; (\d+) slip-links, (\d+) strands", text)
    assert sigma and nodes, text
    assert float(sigma.group(1)) == pytest.approx(float(res["sigma_c"][-1]), abs=1e-6)
    final = res.snapshots[-1]
    assert (int(nodes.group(1)), int(nodes.group(2))) == (final.n_nodes, final.n_strands)
