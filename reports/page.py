"""One report page: figures saved as PNG, embedded in a self-contained HTML file, mirrored as Markdown.

    page = ReportPage("Contact model, finger 1")
    page.text("Tuned with ...")
    page.table(["quantity", "value"], [["eps", 0.08]])
    page.figure(fig, "bends", caption="Load cell against lead-screw position")
    page.heading("Diagram")
    page.diagram(sim.load("diagrams/finger_bend.yaml"), depth=0)   # the block diagram, drawn by Graphviz (SVG)
    page.write("reports/finger1/")      # index.html, report.md, bends.png, diagram.svg (atomic writes)

An SVG (``page.svg``; ``page.diagram`` draws one with sim/graph.py) is written beside the page as ``name.svg`` and,
by default, put inline into the HTML (``inline=False``: an ``<img>`` of that file, so the page is then not
self-contained); the Markdown shows the file with an HTML ``<img>`` tag, its ``![...](...)`` links being the PNGs.

A page rewritten into the same folder removes the figures its previous version wrote and this one does not (a
relay plot of a run that now has no relay test, say): ``.report-files`` in the folder lists what the page wrote.
Other files in the folder are never touched.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

from sim.fileio import atomic_write_bytes, atomic_write_text


class ReportPage:
    def __init__(self, title: str):
        self.title = title
        self._items: list[tuple] = []

    def text(self, paragraph: str) -> None:
        self._items.append(("text", paragraph))

    def table(self, header: list, rows: list[list]) -> None:
        self._items.append(("table", header, rows))

    def figure(self, fig, name: str, caption: str = "", tight: bool = True) -> None:
        """Add a matplotlib figure (rendered to PNG at once, then closed).

        ``tight``: crop to the drawn content (``bbox_inches="tight"``, which draws the figure twice); a figure
        whose layout is already fixed (``fig.subplots_adjust``) passes False and is drawn once.
        """
        import matplotlib.pyplot as plt
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight" if tight else None)
        plt.close(fig)
        self._items.append(("figure", name, buf.getvalue(), caption, "png"))

    def image(self, data: bytes, name: str, ext: str = "gif", caption: str = "") -> None:
        """Add an encoded image (e.g. an animated GIF): written as ``name.ext`` and embedded like a figure."""
        self._items.append(("figure", name, data, caption, ext))

    def heading(self, text: str) -> None:
        """A section heading (``<h2>``, ``## text``)."""
        self._items.append(("heading", text))

    def svg(self, data, name: str, caption: str = "", inline: bool = True) -> None:
        """Add an SVG picture (bytes or text): written as ``name.svg`` beside the page; in the HTML its markup
        inline (``inline``, the default: the page stays self-contained) or an ``<img>`` of the file."""
        text = data.decode("utf-8") if isinstance(data, bytes) else str(data)
        start = text.find("<svg")
        if start < 0:
            raise ValueError(f"{name}: not an SVG picture (no <svg> element)")
        self._items.append(("svg", name, text, caption, inline))

    def diagram(self, diagram, name: str = "diagram", caption: str = "", depth: int | None = 0,
                highlight=(), inline: bool = True) -> bool:
        """Add the block diagram ``diagram`` drawn by Graphviz (``sim.graph.to_dot(diagram, depth, highlight)``,
        rendered to SVG) with :meth:`svg`. Without Graphviz's ``dot`` program (or the graphviz package), one line
        of text says so instead. Returns whether the picture was added."""
        import tempfile

        from sim import graph
        from sim.errors import UserError
        try:
            dot = graph.to_dot(diagram, depth=depth, highlight=highlight)
            with tempfile.TemporaryDirectory() as tmp:
                data = graph.render(dot, Path(tmp) / f"{name}.svg").read_bytes()
        except graph.DotNotFound:
            self.text(f"The diagram's picture needs Graphviz's dot program, which is not installed "
                      f"({graph.INSTALL_HINT}).")
            return False
        except UserError as e:
            self.text(f"The diagram's picture was not drawn: {e.message}.")
            return False
        self.svg(data, name, caption, inline)
        return True

    def write(self, folder) -> Path:
        """Write index.html, report.md and one PNG per figure into ``folder``; returns the HTML path. Figures that
        the page's previous version in ``folder`` wrote and this one does not are removed (module docstring)."""
        folder = Path(folder)
        written = ["index.html", "report.md"] + [f"{i[1]}.{i[4]}" for i in self._items if i[0] == "figure"] + \
            [f"{i[1]}.svg" for i in self._items if i[0] == "svg"]
        _remove_stale(folder, written)
        md = [f"# {self.title}", ""]
        body = [f"<h1>{html.escape(self.title)}</h1>"]
        for item in self._items:
            if item[0] == "text":
                md += [item[1], ""]
                body.append(f"<p>{html.escape(item[1])}</p>")
            elif item[0] == "table":
                header, rows = item[1], item[2]
                md.append("| " + " | ".join(map(str, header)) + " |")
                md.append("|" + "---|" * len(header))
                md += ["| " + " | ".join(map(_fmt, r)) + " |" for r in rows]
                md.append("")
                th = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
                trs = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>"
                              for r in rows)
                body.append(f"<table><tr>{th}</tr>{trs}</table>")
            elif item[0] == "heading":
                md += [f"## {item[1]}", ""]
                body.append(f"<h2>{html.escape(item[1])}</h2>")
            elif item[0] == "svg":
                _, name, text, caption, inline = item
                atomic_write_text(folder / f"{name}.svg", text)
                alt = html.escape(caption or name)
                md += [f'<img src="{name}.svg" alt="{alt}">', "", f"*{caption}*" if caption else "", ""]
                picture = text[text.find("<svg"):] if inline else f'<img src="{html.escape(name)}.svg" alt="{alt}">'
                body.append(f'<figure class="svg">{picture}<figcaption>{html.escape(caption)}</figcaption></figure>')
            else:
                _, name, data, caption, ext = item
                atomic_write_bytes(folder / f"{name}.{ext}", data)
                md += [f"![{caption or name}]({name}.{ext})", "", f"*{caption}*" if caption else "", ""]
                b64 = base64.b64encode(data).decode()
                body.append(f'<figure><img src="data:image/{ext};base64,{b64}" alt="{html.escape(name)}">'
                            f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        style = ("body{font-family:sans-serif;max-width:1000px;margin:2em auto;padding:0 1em}"
                 "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}"
                 "img{max-width:100%}figure.svg svg{max-width:100%;height:auto}figcaption{color:#555;font-size:90%}")
        page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(self.title)}</title>"
                f"<style>{style}</style></head><body>{''.join(body)}</body></html>")
        atomic_write_text(folder / "report.md", "\n".join(md))
        html_path = atomic_write_text(folder / "index.html", page)
        atomic_write_text(folder / MANIFEST, "\n".join(written) + "\n")
        return html_path


MANIFEST = ".report-files"


def _remove_stale(folder: Path, written: list[str]) -> None:
    """Delete the files the previous page in ``folder`` listed in its manifest and this page will not write."""
    try:
        listed = (folder / MANIFEST).read_text().split()
    except OSError:
        return
    for name in set(listed) - set(written):
        if "/" not in name and "\\" not in name and name not in ("", ".", ".."):     # plain names only
            (folder / name).unlink(missing_ok=True)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
