"""The real-city rows of the scale benchmark, on a small tiled city: the line reports what the
benchmark promises, and the city it solves is the tiled import."""

import re

import pytest

from studies._real_cities import _city_line, main


def test_a_tiled_city_line_reports_each_stage():
    line = _city_line((1, 2), 20.0)
    assert line.startswith("delft 1x2") and " bld    320 " in line
    for stage in ("import", "save npz", "load npz", "json", "start-up", "solve", "import+load+solve"):
        assert re.search(rf"{re.escape(stage)} +\d+\.\d+ s", line), stage
    assert re.search(r"peak +\d+ MB", line)
    assert re.search(r"(optimal|feasible|timeout|infeasible|failed)", line)


def test_bad_grids_are_refused(capsys):
    with pytest.raises(SystemExit):
        main(["--grids", "4"])
    assert "--grids" in capsys.readouterr().err
