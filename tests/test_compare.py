"""`bridgelift compare` on malformed or differently sampled results.csv files: one-line errors
naming the file and what is wrong (exit 2), no silent interpolation of a coarse run."""
import json

import numpy as np
import pytest

from bridgelift import cli


def _folder(tmp_path, name, text):
    folder = tmp_path / name
    folder.mkdir()
    (folder / "results.csv").write_text(text)
    return folder


def _compare(capsys, a, b):
    code = cli.main(["compare", str(a), str(b), "--out", str(a.parent / f"cmp-{a.name}-{b.name}")])
    return code, capsys.readouterr()


GOOD = "time,m.x\n0.0,0.0\n1.0,1.0\n2.0,4.0\n"


@pytest.mark.parametrize("text, words", [
    ("time,m.x\n", "only a header, no rows"),
    ("", "empty"),
    ("t,m.x\n0,1\n", "no 'time' column"),
    ("time,m.x\n0,1\nabc,2\n", "line 3: time 'abc' is not a number"),
    ("time,m.x\n0,0\n2,4\n1,1\n", "line 4: time 1.0 s does not follow 2.0 s"),
    ("time,m.x\n0,0\n0,1\n", "line 3: time 0.0 s does not follow 0.0 s"),
    ("time,m.x\n0,0\n1\n", "line 3: 1 values, the header has 2 columns"),
])
def test_malformed_results_give_one_line_error_naming_file_and_line(tmp_path, capsys, text, words):
    bad, good = _folder(tmp_path, "bad", text), _folder(tmp_path, "good", GOOD)
    for a, b in ((bad, good), (good, bad)):
        code, out = _compare(capsys, a, b)
        assert code == 2
        lines = out.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {bad / 'results.csv'}")  # no numpy warning
        assert words in lines[0]
    assert not (tmp_path / "cmp-bad-good").exists() and not (tmp_path / "cmp-good-bad").exists()


def test_a_file_compared_with_itself_differs_by_nothing(tmp_path, capsys):
    a = _folder(tmp_path, "a", GOOD)
    code, out = _compare(capsys, a, a)
    assert code == 0 and "nothing interpolated" in out.out
    rows = (tmp_path / "cmp-a-a" / "compare.csv").read_text().splitlines()[1:]
    assert [float(x) for x in rows[0].split(",")[1:]] == [0.0, 0.0, 0.0, 0.0]


def test_a_coarse_run_is_compared_on_its_own_times_either_way_round(tmp_path, capsys):
    t_fine = np.linspace(0.0, 2.0, 21)
    fine = _folder(tmp_path, "fine", "time,m.x\n" + "".join(f"{t!r},{t * t!r}\n" for t in map(float, t_fine)))
    coarse = _folder(tmp_path, "coarse", GOOD)  # the same x = t^2 every 1 s
    for a, b, whose in ((fine, coarse, "reference"), (coarse, fine, "run")):
        code, out = _compare(capsys, a, b)
        assert code == 0
        grid = json.loads((tmp_path / f"cmp-{a.name}-{b.name}" / "compare.json").read_text())["grid"]
        assert grid in out.out and "interpolated" in grid and "3 times" in grid
        assert grid.startswith(f"on the {whose}'s 3 times")
        stats = (tmp_path / f"cmp-{a.name}-{b.name}" / "compare.csv").read_text().splitlines()[1]
        # At the coarse times both files hold t^2 exactly: interpolating the coarse one onto the
        # fine times would report up to 0.25.
        assert float(stats.split(",")[1]) == pytest.approx(0.0, abs=1e-12)


def test_a_file_with_no_time_inside_the_others_span_is_interpolated_onto_it(tmp_path, capsys):
    wide = _folder(tmp_path, "wide", "time,m.x\n0.0,0.0\n10.0,10.0\n")
    narrow = _folder(tmp_path, "narrow", "time,m.x\n1.0,1.0\n2.0,2.0\n")
    for a, b in ((wide, narrow), (narrow, wide)):
        code, out = _compare(capsys, a, b)
        assert code == 0, out.err
        assert "2 times in 1-2 s" in out.out
