"""Generated folders and output files (scdd.outputs): no write through a symbolic link, an existing
output replaced only with --force, one robot per generated folder, a full disk leaves no truncated
file and names the path; every output path of the command line checked before the work."""
import os

import pytest
from conftest import HalfWrittenFile

from scdd import cli, outputs


def _gen(capsys, *args):
    rc = cli.main(["gen", *map(str, args)])
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One standalone generation of the FIVE-BAR: {relative path: bytes}, the files as they must be."""
    d = tmp_path_factory.mktemp("ref") / "fb"
    assert cli.main(["gen", "five_bar", "-o", str(d), "--standalone"]) == 0
    return {str(p.relative_to(d)): p.read_bytes() for p in d.rglob("*") if p.is_file()}


def _files(d):
    return {str(p.relative_to(d)): p.read_bytes() for p in d.rglob("*") if p.is_file() or p.is_symlink()}


def test_a_planted_file_link_is_not_written_through(tmp_path, capsys):
    target = tmp_path / "system_file"
    target.write_text("precious\n")
    d = tmp_path / "fw"
    d.mkdir()
    (d / "five_bar.h").symlink_to(target)
    for force in ([], ["--force"]):
        rc, err = _gen(capsys, "five_bar", "-o", d, *force)
        assert rc == 2 and f"{d / 'five_bar.h'}: is a symbolic link" in err and "Traceback" not in err
        assert target.read_text() == "precious\n"
        assert sorted(os.listdir(d)) == ["five_bar.h"]  # checked before anything was written


def test_a_planted_folder_link_receives_nothing(tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    d = tmp_path / "fw"
    d.mkdir()
    (d / "scdd").symlink_to(other)
    rc, err = _gen(capsys, "five_bar", "-o", d, "--standalone", "--force")
    assert rc == 2 and f"{d / 'scdd'}: is a symbolic link" in err
    assert os.listdir(other) == []
    # the folder the user names may itself be a link (a build folder on another disk): written there
    (tmp_path / "mine").symlink_to(other)
    assert _gen(capsys, "five_bar", "-o", tmp_path / "mine")[0] == 0 and (other / "five_bar.c").is_file()
    # and the writer itself, past the command line's check: a link made between check and write
    with pytest.raises(outputs.OutputError, match="symbolic link"):
        outputs._open_dir("scdd", os.open(d, os.O_RDONLY | os.O_DIRECTORY), str(d / "scdd"))


def test_existing_output_is_replaced_only_with_force(tmp_path, capsys, reference):
    d = tmp_path / "fw"
    assert _gen(capsys, "five_bar", "-o", d, "--standalone")[0] == 0
    assert _files(d) == reference
    (d / "five_bar.c").write_text("/* my edits */\n")
    rc, err = _gen(capsys, "five_bar", "-o", d, "--standalone")
    assert rc == 2 and f"{d / 'five_bar.h'}: exists" in err and "--force replaces" in err
    assert (d / "five_bar.c").read_text() == "/* my edits */\n"
    assert _gen(capsys, "five_bar", "-o", d, "--standalone", "--force")[0] == 0
    assert _files(d) == reference
    # hilgen the same
    h = tmp_path / "msg"
    assert cli.main(["hilgen", "five_bar", "-o", str(h)]) == 0
    assert cli.main(["hilgen", "five_bar", "-o", str(h)]) == 2 and "--force" in capsys.readouterr().err
    (h / "five_bar.lcm").unlink()
    (h / "five_bar.lcm").symlink_to(tmp_path / "elsewhere.lcm")
    assert cli.main(["hilgen", "five_bar", "-o", str(h), "--force"]) == 2
    assert "symbolic link" in capsys.readouterr().err and not (tmp_path / "elsewhere.lcm").exists()


def test_a_folder_of_another_robot_is_refused(tmp_path, capsys):
    d = tmp_path / "fw"
    assert _gen(capsys, "five_bar", "-o", d)[0] == 0
    before = _files(d)
    for args in (["triglide"], ["triglide", "--force"], ["five_bar", "--prefix", "fb2", "--force"]):
        rc, err = _gen(capsys, args[0], "-o", d, *args[1:])
        assert rc == 2 and "holds the generated code of robot 'five_bar'" in err and "another folder" in err, err
        assert _files(d) == before


def test_a_full_disk_leaves_no_truncated_file_and_names_the_path(tmp_path, capsys, monkeypatch, reference):
    """ENOSPC in the middle of the fifth file: half of it written, then the error. Nothing is
    replaced (a fresh folder keeps no generated file, an earlier generation stays whole), no
    temporary stays, and the message names the file."""
    real_fdopen = os.fdopen
    calls = [0]

    def fdopen(fd, *a, **k):
        calls[0] += 1
        f = real_fdopen(fd, *a, **k)
        return HalfWrittenFile(f) if calls[0] == 5 else f

    d = tmp_path / "fw"
    old = tmp_path / "old"
    assert _gen(capsys, "five_bar", "-o", old, "--standalone")[0] == 0
    monkeypatch.setattr(outputs.os, "fdopen", fdopen)
    for folder, force, expect in ((d, [], {}), (old, ["--force"], reference)):
        calls[0] = 0
        rc, err = _gen(capsys, "five_bar", "-o", folder, "--standalone", *force)
        assert rc == 2 and "No space left on device" in err and f"scdd gen: {folder}/" in err, err
        named = err.split("scdd gen: ")[1].split(": No space")[0]
        assert os.path.relpath(named, folder) in reference  # the path of a file it was writing
        assert _files(folder) == expect  # no generated file, no truncated one, no temporary


def test_single_output_files_refuse_links_and_are_whole(tmp_path):
    target = tmp_path / "t"
    target.write_text("keep")
    (tmp_path / "link.json").symlink_to(target)
    with pytest.raises(outputs.OutputError, match="symbolic link"):
        outputs.write_file(tmp_path / "link.json", "{}")
    assert target.read_text() == "keep"
    p = outputs.write_file(tmp_path / "new" / "dir" / "x.json", "{}")
    assert p.read_text() == "{}" and os.listdir(p.parent) == ["x.json"]


# every subcommand with an output path: the command's work replaced by a marker, the output path a
# file inside a file (no folder can be made there): exit 2 naming the path, and the work never ran
OUTPUT_CASES = [
    ("gen", "_gen", ["five_bar", "-o", "{bad}"]),
    ("hilgen", "_hilgen", ["five_bar", "-o", "{bad}"]),
    ("reproduce", "_reproduce", ["five_bar", "--out", "{bad}"]),
    ("diagnose", "_diagnose", ["five_bar", "x.csv", "--out", "{bad}"]),
    ("embedded", "_embedded", ["five_bar", "--json", "{bad}"]),
    ("complexity", "_complexity", ["--out", "{bad}"]),
    ("bench", "_bench", ["--out", "{bad}"]),
    ("bench", "_bench", ["--out", "{ok}", "--json", "{bad}"]),
    ("float", "_float", ["--out", "{bad}"]),
    ("float", "_float", ["--out", "{ok}", "--json", "{bad}"]),
    ("validate", "_validate", ["five_bar", "--json", "{bad}"]),
    ("longrun", "_longrun", ["--out", "{bad}"]),
    ("fuzz", "_fuzz", ["--out", "{bad}"]),
    ("export", "_export", ["five_bar", "--mjcf", "{bad}"]),
    ("import", "_import", ["m.xml", "-o", "{bad}"]),
    ("log2csv", "_log2csv", ["x.lcmlog", "-o", "{bad}"]),
    ("synth", "_synth", ["five_bar", "--effect", "none", "-o", "{bad}"]),
]


@pytest.mark.parametrize("cmd,fn,args", OUTPUT_CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(OUTPUT_CASES)])
def test_output_paths_are_checked_before_the_work(tmp_path, capsys, monkeypatch, cmd, fn, args):
    (tmp_path / "a_file").write_text("x")
    bad = tmp_path / "a_file" / "sub" / "out.json"
    ran = []
    monkeypatch.setattr(cli, fn, lambda a: ran.append(a) or 0)
    argv = [x.format(bad=bad, ok=tmp_path / "ok" / "o.md") for x in args]
    assert cli.main([cmd, *argv]) == 2
    err = capsys.readouterr().err
    assert not ran and f"scdd {cmd}: {tmp_path / 'a_file'}" in err and "Traceback" not in err, err
    assert sorted(os.listdir(tmp_path)) == ["a_file"]  # nothing made


def test_float_json_into_a_new_folder_is_made(tmp_path, monkeypatch, capsys):
    """`scdd float --json missing/dir/x.json`: the folder is made (as for --out), the figures land there."""
    from scdd.verify import floatcheck

    monkeypatch.setattr(floatcheck, "report", lambda: ("# float\n", {"x": 1.0}))
    out = tmp_path / "missing" / "dir" / "x.json"
    assert cli.main(["float", "--out", str(tmp_path / "md" / "f.md"), "--json", str(out)]) == 0
    assert out.read_text().replace(" ", "").replace("\n", "") == '{"x":1.0}'


def test_a_description_file_name_cannot_add_build_rules(tmp_path, capsys):
    """The description's file name goes into the banner comment of every generated file: a newline
    in it ended the comment of the Makefile and CMakeLists.txt and made the rest a rule or a command
    that `make -n` or `cmake` ran (`$(shell ...)`, `execute_process(...)`); "*/" would close a C
    comment. The name is shown with such characters replaced."""
    import shutil
    import subprocess

    from scdd.model.description import ROBOTS_DIR

    for evil in ("ev\n$(shell touch PWNED)\n#.toml", "ev\nexecute_process(COMMAND touch PWNED)\n#.toml"):
        src = tmp_path / evil
        shutil.copy(ROBOTS_DIR / "five_bar.toml", src)
        d = tmp_path / "g"
        assert _gen(capsys, src, "-o", d, "--force", "--no-step-limits")[0] == 0  # no host build needed here
        for f in ("Makefile", "CMakeLists.txt", "five_bar.h", "five_bar.c"):
            first = (d / f).read_text().splitlines()[0]
            assert first.startswith(("# GENERATED", "/* GENERATED")) and "from ev?" in first, (f, first)
        if shutil.which("make"):
            subprocess.run(["make", "-n"], cwd=d, capture_output=True)
            assert not (d / "PWNED").exists()
    assert outputs.comment_safe("a*/b\\") == "a*?b?" and outputs.comment_safe("x\ty\r\n") == "x?y??"


def test_gen_n_ek_and_rigid_say_what_they_name(tmp_path, capsys):
    """scdd gen --n-ek N generates the model with N elastic coordinates per chain (as validate and
    export; it did not exist), and --n-ek and --rigid say the name the model's symbols get (the
    prefix changed without a word)."""
    from scdd.model import description as D

    rc = cli.main(["gen", "five_bar", "-o", str(tmp_path / "n2"), "--n-ek", "2"])
    out = capsys.readouterr().out
    want = D.load("five_bar").with_elastic_dof(2)
    assert rc == 0 and want.name == "five_bar_n2"
    h = (tmp_path / "n2" / "five_bar_n2.h").read_text()
    # the header's sizes are those of the description with two elastic coordinates per chain
    assert f"#define FIVE_BAR_N2_NT {want.n_v} " in h and want.n_v > D.load("five_bar").n_v, want.n_v
    assert "symbols five_bar_n2_*, macros FIVE_BAR_N2_*" in out, out
    rc = cli.main(["gen", "five_bar", "-o", str(tmp_path / "rg"), "--rigid"])
    out = capsys.readouterr().out
    assert rc == 0 and (tmp_path / "rg" / "five_bar_rigid.h").is_file()
    assert "--rigid: the rigid model five_bar_rigid: symbols five_bar_rigid_*" in out, out
    # the two together contradict each other: refused, nothing written
    rc = cli.main(["gen", "five_bar", "-o", str(tmp_path / "both"), "--rigid", "--n-ek", "2"])
    assert rc == 2 and "--rigid" in capsys.readouterr().err and not (tmp_path / "both").exists()


def test_gen_takes_the_reference_robot_over_a_folder_of_its_name(tmp_path, capsys, monkeypatch):
    """`scdd gen hexa` in a folder that holds a `hexa/` folder (e.g. an earlier `-o hexa`) is the
    reference HEXA (it was "no such robot description file"); a file of that name is still the file."""
    from scdd.model import description as D

    monkeypatch.chdir(tmp_path)
    (tmp_path / "hexa").mkdir()
    assert cli.main(["gen", "hexa", "-o", "hexa", "--no-step-limits"]) == 0, capsys.readouterr().err
    assert (tmp_path / "hexa" / "hexa.h").is_file()
    # a file named like a reference robot: the file (here a FIVE-BAR under the name hexa)
    other = tmp_path / "other"
    other.mkdir()
    monkeypatch.chdir(other)
    (other / "hexa").write_bytes((D.ROBOTS_DIR / "five_bar.toml").read_bytes())
    assert cli.main(["gen", "hexa", "-o", "g", "--no-step-limits"]) == 0
    assert (other / "g" / "five_bar.h").is_file() and not (other / "g" / "hexa.h").exists()
