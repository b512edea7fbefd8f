"""``physrig batch``'s summary: ``summary.csv`` and ``summary.json`` (a row a take) and
``index.html`` (a thumbnail and the numbers a take, with links to its files)."""

from __future__ import annotations

import csv
import html
import json
from pathlib import Path

from physrig import __version__
from physrig.io import atomic_output

COLUMNS = ("take", "status", "frames", "seconds", "wall_s", "realtime_factor", "fit_residual_px", "no_face_frames",
           "error", "video")


def write_summary(outdir: Path, rows: list[dict]) -> None:
    """The summary files in ``outdir`` (each written whole or not at all)."""
    with atomic_output(outdir / "summary.csv", "batch summary") as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    with atomic_output(outdir / "summary.json", "batch summary") as tmp:
        counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed", "not run")}
        tmp.write_text(json.dumps({"physrig": __version__, "takes": rows, "counts": counts}, indent=1))
    with atomic_output(outdir / "index.html", "batch index") as tmp:
        tmp.write_text(_index(outdir, rows))


def _index(outdir: Path, rows: list[dict]) -> str:
    from pipeline._batch import OUTPUTS

    cells = []
    for row in rows:
        take = row["take"]
        name = html.escape(take)
        ok = row["status"] in ("done", "skipped")
        thumb = f'<img src="{name}/thumbnail.jpg" width="320" alt="{name}">' if ok else ""
        links = " ".join(f'<a href="{name}/{html.escape(f.format(take=take))}">{kind}</a>'
                         for kind, f in OUTPUTS.items() if ok and kind != "thumbnail")
        numbers = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(row[k]))}</td></tr>"
                          for k in COLUMNS[1:-1] if row.get(k) not in ("", None))
        cells.append(f'<div class="take {html.escape(row["status"].replace(" ", "-"))}"><h2>{name}</h2>{thumb}'
                     f"<table>{numbers}</table><p>{links}</p></div>")
    return ("<!doctype html><html><head><meta charset=\"utf-8\"><title>physrig batch</title><style>"
            "body{font-family:sans-serif}.take{display:inline-block;vertical-align:top;margin:8px;padding:8px;"
            "border:1px solid #ccc;width:340px}.failed{background:#fee}th{text-align:left;padding-right:8px}"
            f"</style></head><body><h1>physrig batch: {html.escape(str(outdir))}</h1>{''.join(cells)}</body></html>\n")
