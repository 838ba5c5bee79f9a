"""The example notebook runs top to bottom through the public API, without error or warning."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
NOTEBOOK = ROOT / "examples" / "study_walkthrough.py"

jupytext = pytest.importorskip("jupytext", reason="jupytext is in the 'dev' extra")
nbclient = pytest.importorskip("nbclient", reason="nbclient is in the 'dev' extra")
nbformat = pytest.importorskip("nbformat", reason="nbformat is in the 'dev' extra")
pytest.importorskip("ipykernel", reason="ipykernel is in the 'dev' extra")

# Run first in the kernel: any warning raised by the notebook's code becomes an error.
STRICT = "import warnings\nwarnings.simplefilter('error')"


def test_notebook_uses_only_the_public_api():
    import ast

    import assistme_study as am

    tree = ast.parse(NOTEBOOK.read_text(encoding="utf-8"))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not {m for m in imported if m and m.startswith("assistme_study.")}
    used = {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == "am"}
    assert used and used <= set(am.__all__), used - set(am.__all__)


def test_notebook_executes_without_error_or_warning():
    nb = jupytext.read(NOTEBOOK)
    nb.cells.insert(0, nbformat.v4.new_code_cell(STRICT))
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT)}})
    client.execute()  # raises CellExecutionError on any error (warnings are errors here)
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            assert out.get("output_type") != "error", out
            assert not (out.get("output_type") == "stream" and out.get("name") == "stderr"), \
                out.get("text")
    html = [o for c in nb.cells for o in c.get("outputs", [])
            if "text/html" in o.get("data", {})]
    assert any("Friedman" in o["data"]["text/html"] for o in html)   # MetricAnalysis
    assert any("CostMap" in o["data"]["text/html"] for o in html)    # CostMap
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in
              o.get("data", {})]
    assert len(images) >= 3
