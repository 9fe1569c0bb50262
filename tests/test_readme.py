"""Keep the documented examples true: the diagram-file reference (docs/reference.md) runs and equals
diagrams/pid_step.yaml, and the README's links lead to files that exist."""

import re
from pathlib import Path

import numpy as np

import sim
from sim.loader import loads

ROOT = Path(__file__).resolve().parent.parent


def yaml_blocks():
    return re.findall(r"```yaml\n(.*?)```", (ROOT / "docs" / "reference.md").read_text(), flags=re.S)


def test_readme_reference_diagram_runs_like_the_shipped_one():
    text = next(b for b in yaml_blocks() if b.startswith("name: pid-step"))    # the YAML reference's example
    readme = sim.run(loads(text, name="docs/reference.md"))
    shipped = sim.run(sim.load(ROOT / "diagrams" / "pid_step.yaml"))
    assert readme.names == shipped.names
    assert np.array_equal(readme["plant.y"], shipped["plant.y"])


def test_readme_subsystem_example_builds():
    snippet = next(b for b in yaml_blocks() if "subsystems:" in b and "scaled" in b)
    snippet = re.sub(r"^  ", "", snippet, flags=re.M)       # it is indented inside a list item
    text = "duration: 0.01\n" + snippet + "  src: {type: Constant, value: 2.0}\nwires: [src.y -> a.u]\n"
    r = sim.run(loads(text))
    assert r["a.y"][0] == 6.0 and "a.g.y" in sim.engine.select_signals(loads(text).flatten(), ["a.g.*"])


def test_readme_is_a_landing_page_whose_links_exist():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    for page in ("README.md", *[str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md")]):
        base = (ROOT / page).parent
        for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", (ROOT / page).read_text()):
            if not link.startswith(("http:", "https:")):
                assert (base / link).exists(), f"{page}: broken link {link}"
