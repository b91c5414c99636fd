"""The check of a project the command line refuses, which the tests of each shape kind share
(tests/test_lines.py, tests/test_points.py); on sys.path through tests/conftest.py."""

from __future__ import annotations

import json
import os

from trapeze import cli


def assert_solve_refuses(doc: dict, folder, name: str, message: str, capsys) -> None:
    """``trapeze solve`` of ``doc`` written as ``folder/name`` exits 2 with one line on stderr that holds
    ``message``, prints nothing else and writes no result: the folder holds the project alone."""
    path = folder / name
    path.write_text(json.dumps(doc))
    out = folder / (os.path.splitext(name)[0] + ".result.json")
    code = cli.main(["solve", str(path), "-o", str(out)])
    stdout, err = capsys.readouterr()
    assert code == 2 and stdout == ""
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not out.exists() and sorted(os.listdir(folder)) == [name]
