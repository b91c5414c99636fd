"""The README's `trapeze ...` commands work as written, in a fresh clone after `make demo`.

Every shell block of README.md is read; each line that runs `trapeze` (a `$ ` prompt in front marks the
commands of a block that also shows their output) is parsed by the real command line's parser, so an
option the command does not have fails here. Every file a command reads must be in the repository or be
written by an earlier command of the same block; the cheap commands (solve, import-fspy, snap) then run,
block by block, in a copy of the repository's examples, and must exit 0 and write what they name; every
project a command reads or writes must find its photos' images. Where a block shows a command's output, the
output it prints is that (a timing in ms aside; `...` ends a line early).

`trapeze build` is not run here: it needs the bpy module and some seconds, and
tests/blender/test_build_cli.py runs the README's build command on the same example.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil

import pytest

from trapeze import cli, core

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(REPO, "README.md")
#: The subcommands run here; the others are only checked (see the module docstring).
RUN = {"solve", "import-fspy", "snap"}


def shell_blocks(text: str) -> list[tuple[int, str]]:
    """(line number, body) of every ```sh block."""
    found = re.finditer(r"^```sh\n(.*?)^```", text, re.M | re.S)
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in found]


def commands(body: str) -> list[tuple[list[str], list[str]]]:
    """The block's trapeze commands, each (argv after `trapeze`, the output lines shown under it)."""
    lines = body.splitlines()
    prompted = any(line.startswith("$ ") for line in lines)
    out: list[tuple[list[str], list[str]]] = []
    for line in lines:
        if prompted and not line.startswith("$ "):
            if out:
                out[-1][1].append(line)
            continue
        argv = shlex.split(line[2:] if prompted else line, comments=True)
        if argv and argv[0] == "trapeze":
            out.append((argv[1:], []))
        elif prompted:
            out.append(([], []))  # another program's prompt: its output is not ours
    return [(argv, shown) for argv, shown in out if argv]


def files_of(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the files the command reads, the files and folders it writes), from the real parser's reading of it."""
    command = argv[0]
    if command in ("--help", "-h", "--version"):
        return [], []
    args = cli.build_parser().parse_args(argv)
    if command == "solve":
        outs = []
        if args.out_dir:
            outs = [os.path.join(args.out_dir, os.path.splitext(os.path.basename(p))[0] + ".result.json")
                    for p in args.projects]
        elif args.output not in (None, "-"):
            outs = [args.output]
        return list(args.projects), outs
    if command == "import-fspy":
        return [args.fspy], [args.output]
    if command in ("snap", "build"):
        return [args.project], [args.output] + ([args.render] if getattr(args, "render", None) else [])
    raise AssertionError(f"the README runs `trapeze {command}`, which this test does not know: add it")


BLOCKS = [(line, commands(body)) for line, body in shell_blocks(open(README, encoding="utf-8").read())]
BLOCKS = [(line, cmds) for line, cmds in BLOCKS if cmds]


def test_the_readme_shows_trapeze_commands():
    seen = {argv[0] for _, cmds in BLOCKS for argv, _ in cmds}
    assert {"solve", "snap", "import-fspy", "build"} <= seen, seen


@pytest.mark.parametrize("line, cmds", BLOCKS, ids=[f"README.md:{line}" for line, _ in BLOCKS])
def test_every_file_a_readme_command_reads_exists_or_is_written_before(line, cmds):
    written: set[str] = set()
    for argv, _ in cmds:
        reads, writes = files_of(argv)
        for path in reads:
            assert os.path.normpath(path) in written or os.path.exists(os.path.join(REPO, path)), (
                f"README.md:{line}: `trapeze {' '.join(argv)}` reads {path}, which is not in the repository "
                "and no earlier command of its block writes")
        written.update(os.path.normpath(p) for p in writes)


def _normalised(text: str) -> str:
    return re.sub(r"\b\d+ ms\b", "N ms", text.rstrip())


def _assert_shows(shown: list[str], printed: list[str], where: str) -> None:
    """Each shown line is a printed line (with `...` at its end: the start of one), in order."""
    printed = [_normalised(p) for p in printed]
    i = 0
    for s in shown:
        s = _normalised(s)
        prefix = s.endswith("...")
        want = s[:-3].rstrip() if prefix else s
        while i < len(printed) and not (printed[i].startswith(want) if prefix else printed[i] == want):
            i += 1
        assert i < len(printed), f"{where}: the README shows {s!r}; the command printed:\n" + "\n".join(printed)
        i += 1


def _assert_images_found(project_path: str, where: str) -> None:
    project = core.load_project(project_path)
    for photo in project.photos:
        image = project.image_path(photo)
        assert image is None or os.path.isfile(image), f"{where}: {project_path}'s photo {photo.id}: no image {image}"


@pytest.mark.parametrize("line, cmds", [b for b in BLOCKS if any(argv[0] in RUN for argv, _ in b[1])],
                         ids=[f"README.md:{line}" for line, cmds in BLOCKS if any(a[0] in RUN for a, _ in cmds)])
def test_the_readme_commands_run_as_written(line, cmds, tmp_path, monkeypatch, capsys):
    """In a folder laid out like the clone (a copy of examples/), each command of the block in order."""
    if any(argv[0] == "snap" for argv, _ in cmds):
        pytest.importorskip("PIL", reason="trapeze snap reads the photos with Pillow (the image extra)")
    shutil.copytree(os.path.join(REPO, "examples"), tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    for argv, shown in cmds:
        where = f"README.md:{line}: trapeze {' '.join(argv)}"
        reads, writes = files_of(argv)
        if argv[0] not in RUN:
            continue
        code = cli.main(argv)
        out, err = capsys.readouterr()
        assert code == 0, f"{where}: exit status {code}\n{err}"
        for path in writes:
            assert os.path.exists(path), f"{where}: wrote no {path}"
        for path in reads + writes:
            if path.endswith(".json") and not path.endswith(".result.json"):
                _assert_images_found(path, where)
        if shown:
            _assert_shows(shown, (err + out).splitlines(), where)
