"""Write each percent-format script ``NN_*.py`` here as a Jupyter notebook ``NN_*.ipynb``.

The scripts are the reviewed source; run ``python notebooks/sync.py`` after
editing one. Cells start at ``# %%`` lines; ``# %% [markdown]`` cells hold
markdown as ``# `` comments. (jupytext reads the same format.)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).parent


def cells(source: str) -> list:
    out, kind, buf = [], None, []

    def flush():
        if kind is None:
            return
        text = "\n".join(buf).strip("\n")
        if kind == "markdown":
            text = "\n".join(line[2:] if line.startswith("# ") else line.lstrip("#") for line in text.splitlines())
        out.append((kind, text))

    for line in source.splitlines():
        if line.startswith("# %%"):
            flush()
            kind, buf = ("markdown" if "[markdown]" in line else "code"), []
        elif kind is not None:
            buf.append(line)
    flush()
    return out


def notebook(source: str) -> dict:
    nb_cells = []
    for kind, text in cells(source):
        cell = {"cell_type": kind, "metadata": {}, "source": text.splitlines(keepends=True)}
        if kind == "code":
            cell.update(execution_count=None, outputs=[])
        nb_cells.append(cell)
    return {"cells": nb_cells, "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python",
                                                           "name": "python3"},
                                            "jupytext": {"formats": "ipynb,py:percent"}},
            "nbformat": 4, "nbformat_minor": 5}


def main() -> int:
    for py in sorted(HERE.glob("[0-9][0-9]_*.py")):
        nb = py.with_suffix(".ipynb")
        nb.write_text(json.dumps(notebook(py.read_text()), indent=1) + "\n")
        print(f"wrote {nb.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
