"""The README and the pages of docs/: every relative link and anchor resolves, the README stays a
ten-minute read whose quick start is the Makefile's two commands, and every shell and Python block
runs as written (from an empty folder, with the venv as `.venv`), or is skipped for a reason
stated here."""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from scdd import resources

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", REPO / "CHANGELOG.md", *sorted((REPO / "docs").glob("*.md"))]
README_MAX_LINES = 400  # a newcomer's ten minutes (issue 23)
RUN_LANGS = {"sh", "bash", "python"}

# blocks not run, by (page, first line), each with its reason; every entry must name a block that
# exists (test_every_skip_names_a_block), so the list cannot go stale
SKIP = {
    ("README.md", "make run    # set up, reproduce the chapter's FIVE-BAR verification (out/five_bar/), then a 3 s"):
        "the quick start itself: it sets up the machine, and make test is this suite",
    ("README.md", "pip install .                      # core: numpy, cffi, tomli_w, tomlkit"):
        "installs into the running venv; test_install.py installs from the root into a fresh venv",
    ("embedding.md", "cmake -S . -B build/cmake -DPython3_EXECUTABLE=$PWD/.venv/bin/python"):
        "installs into /opt and builds every reference robot (minutes); test_embedded.py and "
        "test_product.py run this build and the install into a temporary prefix",
    ("loop.md", ".venv/bin/scdd hil five_bar --duration 5 --out out/hil [--rate 1000] [--trajectory reference|sines]"):
        "a synopsis: the optional arguments in brackets are not a command (the README's data path runs the loop)",
    ("loop.md", ".venv/bin/scdd hil five_bar --effect payload --param mass=0.5 --duration 8 --trajectory sines --out out/hil-payload"):
        "examples with elided arguments (...), and three 8 s loops: takes minutes; the README's data "
        "path runs a loop with an effect and its diagnosis",
    ("measured-data.md", ".venv/bin/scdd synth five_bar --effect payload --effect encoder_offset --seed 1 -o data.csv   # or your own data"):
        "takes half a minute or more (8 s of data, a diagnosis with its plots); the README's data path "
        "runs a diagnosis, test_diagnose.py runs synth and diagnose on hundreds of datasets",
    ("embedding.md", "cmake -S fw -B build/fw-host -DCMAKE_PREFIX_PATH=/opt/scdd"):
        "needs an install and the page's three files of fw/: test_cross_install.py writes those files "
        "from the page and runs this block, with its own install prefix for /opt/scdd",
    ("mujoco-pinocchio-urdf.md", ".venv/bin/scdd import model.xml -o robot.toml                    # MuJoCo XML (MJCF)"):
        "needs the user's own model.xml and model.urdf; test_import.py imports exported and hand-written models",
}


def _outside_code(text):
    """The text without fenced blocks and inline code spans (links and headings are read there)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def slug(heading):
    """GitHub's anchor of a heading: lower case, markup and punctuation dropped (but - and _),
    spaces to hyphens."""
    s = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip()).lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(page):
    seen, out = {}, set()
    for line in _outside_code(page.read_text()).split("\n"):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            s = slug(m.group(1))
            n = seen.get(s, 0)
            seen[s] = n + 1
            out.add(s if n == 0 else f"{s}-{n}")
    return out


def links(page):
    return re.findall(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", _outside_code(page.read_text()))


def test_slug_is_githubs():
    assert slug("What the numbers are") == "what-the-numbers-are"
    assert slug("The test suite's figures") == "the-test-suites-figures"
    assert slug("Float and the target") == "float-and-the-target"
    assert slug("`scdd synth`: data, n_ek (1)") == "scdd-synth-data-n_ek-1"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_links_resolve(page):
    """Every link is relative (nothing outside the repository is cited) and names an existing file
    of the repository, and its #anchor a heading of that file."""
    assert page.exists(), page
    bad = []
    for target in links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):
            bad.append(f"{target}: a link outside the repository")
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists() or REPO not in (dest, *dest.parents):
            bad.append(f"{target}: no such file in the repository")
        elif anchor and (dest.suffix != ".md" or anchor not in anchors(dest)):
            bad.append(f"{target}: no heading #{anchor} in {dest.relative_to(REPO)}")
    urls = re.findall(r"https?://\S+", _outside_code(page.read_text()))
    bad += [f"{u}: an address outside the repository" for u in urls]
    assert not bad, f"{page.relative_to(REPO)}:\n  " + "\n  ".join(bad)


def test_readme_points_to_every_page_of_docs():
    """No page of docs/ is an orphan: the README links each one."""
    linked = {(REPO / t.partition("#")[0]).resolve() for t in links(REPO / "README.md")}
    orphans = [p.name for p in sorted((REPO / "docs").glob("*.md")) if p.resolve() not in linked]
    assert not orphans, f"pages of docs/ the README does not link: {orphans}"


def test_link_check_fails_on_a_broken_link(tmp_path):
    """The check above can fail: a missing file and a missing anchor are both found."""
    (tmp_path / "a.md").write_text("# Title\n\n[x](b.md) [y](#nope) [z](#title) `[c](code.md)`\n")
    assert links(tmp_path / "a.md") == ["b.md", "#nope", "#title"]
    assert anchors(tmp_path / "a.md") == {"title"}


def _section(text, heading):
    m = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    assert m, f"README.md has no section '## {heading}'"
    return m.group(1)


def test_readme_is_short_and_its_quick_start_is_the_makefiles():
    text = (REPO / "README.md").read_text()
    n = text.count("\n")
    assert n <= README_MAX_LINES, f"README.md has {n} lines, at most {README_MAX_LINES}: move detail into docs/"
    blocks = [b for lang, _, b in _blocks(_section(text, "Quick start")) if lang in ("sh", "bash")]
    assert len(blocks) == 1, "the quick start is one shell block"
    commands = [ln.split("#")[0].strip() for ln in blocks[0].split("\n")]
    assert [c for c in commands if c] == ["make run", "make test"]
    targets = re.findall(r"^([\w-]+):", (REPO / "Makefile").read_text(), flags=re.M)
    assert "run" in targets and "test" in targets
    ci = [ln.strip() for ln in (REPO / ".ci" / "run").read_text().split("\n") if not ln.strip().startswith("#")]
    assert "make test" in ci, ".ci/run must run the README's test command"


def _blocks(text):
    """(language, first line number, body) of every fenced block."""
    out, lines, i = [], text.split("\n"), 0
    while i < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[i])
        if m:
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            out.append((m.group(1), i + 1, "\n".join(lines[i + 1:j])))
            i = j
        i += 1
    return out


def _runnable():
    out = []
    for page in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for lang, line, body in _blocks(page.read_text()):
            if lang in RUN_LANGS:
                out.append(pytest.param(page.name, lang, body, id=f"{page.name}:{line}"))
    return out


BLOCKS = _runnable()


def test_every_skip_names_a_block():
    firsts = {(b.values[0], b.values[2].split("\n")[0]) for b in BLOCKS}
    assert not set(SKIP) - firsts, f"skips naming no block: {sorted(set(SKIP) - firsts)}"


def _env(tmp_path):
    venv = Path(sys.prefix)
    (tmp_path / ".venv").symlink_to(venv, target_is_directory=True)
    env = dict(os.environ, PATH=f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
               SCDD_CACHE=str(resources.cache_root()), MPLBACKEND="Agg")
    return env


def _uses_loop(body):
    return "scdd hil" in body


def _payload_found(cwd):
    """The README's data path: the diagnosis names the payload, its mass within 10% of the 0.5 kg
    the plant carries (test_hil.py's bound for a loop's log)."""
    r = json.loads((cwd / "out" / "diag" / "diagnosis.json").read_text())
    found = {e["effect"]: e["parameters"] for e in r["effects"]}
    return r["effect"] == "payload" and abs(found["payload"]["mass"] - 0.5) <= 0.05


# what the page says the block's output is, checked after it ran
CLAIMS = {
    ("README.md", ".venv/bin/scdd hil five_bar --effect payload"): lambda cwd: _payload_found(cwd),
    ("README.md", ".venv/bin/scdd check five_bar"):
        lambda cwd: (cwd / "fw" / "five_bar.h").exists() and (cwd / "fw" / "scdd" / "scdd.h").exists(),
    ("README.md", "import matplotlib.pyplot as plt"): lambda cwd: (cwd / "e1.png").stat().st_size > 0,
}


@pytest.mark.parametrize("page,lang,body", BLOCKS)
def test_block_runs(page, lang, body, tmp_path):
    first = body.split("\n")[0]
    if (page, first) in SKIP:
        pytest.skip(SKIP[(page, first)])
    env = _env(tmp_path)
    if lang == "python":
        cmd = [str(Path(sys.prefix) / "bin" / "python"), "-c", body]
    elif _uses_loop(body):
        # the loop's messages stay in a network namespace of this test's own (scdd hil makes another
        # one inside it for its processes)
        if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
            pytest.skip("uses the loop, which needs root, unshare and ip for its network namespace")
        cmd = ["unshare", "--net", "--", "bash", "-c",
               "ip link set lo up && ip route add 224.0.0.0/4 dev lo && bash -e -c \"$0\"", body]
    else:
        cmd = ["bash", "-e", "-c", body]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (f"{page}: the block starting `{first}` failed (exit {r.returncode}):\n"
                               f"{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    for (p, start), check in CLAIMS.items():
        if p == page and first.startswith(start):
            assert check(tmp_path), f"{page}: the block starting `{first}` ran, but not to what the page says"
