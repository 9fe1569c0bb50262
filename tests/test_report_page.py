"""reports/page.py: a page rewritten into its folder removes the figures only its previous version wrote."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from reports.page import MANIFEST, ReportPage  # noqa: E402


def page(*figures):
    p = ReportPage("a page")
    p.text("some text")
    for name in figures:
        p.figure(plt.figure(), name)
    return p


def test_a_rewritten_page_removes_only_its_own_stale_figures(tmp_path):
    (tmp_path / "notes.txt").write_text("the user's")
    (tmp_path / "other.png").write_bytes(b"not the page's")
    page("bode", "relay").write(tmp_path)
    assert (tmp_path / "relay.png").is_file()
    assert sorted((tmp_path / MANIFEST).read_text().split()) == ["bode.png", "index.html", "relay.png", "report.md"]
    page("bode").write(tmp_path)                    # the new run has no relay figure
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [MANIFEST, "bode.png", "index.html", "notes.txt", "other.png", "report.md"]
    assert "relay.png" not in (tmp_path / "report.md").read_text()


def test_a_manifest_cannot_reach_outside_the_folder(tmp_path):
    outside = tmp_path / "keep.png"
    outside.write_bytes(b"x")
    folder = tmp_path / "report"
    folder.mkdir()
    (folder / MANIFEST).write_text("../keep.png\n/abs/path.png\nindex.html\n")
    page().write(folder)
    assert outside.is_file() and (folder / "index.html").is_file()


def test_a_new_folder_gets_its_manifest(tmp_path):
    page("fig").write(tmp_path / "new")
    assert (tmp_path / "new" / MANIFEST).read_text().split() == ["index.html", "report.md", "fig.png"]
