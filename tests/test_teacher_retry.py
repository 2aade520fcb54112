"""An uncertified communication teacher (an incumbent at the time limit) is solved once more
with a longer limit, and one cached uncertified before that existed is solved again."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")

import arm2air_opt as ao  # noqa: E402
from arm2air_learn import _teachers  # noqa: E402
from arm2air_learn._teachers import TeacherSettings, build_teachers, solve_teacher  # noqa: E402
from conftest import detour_chain, wall_scenario  # noqa: E402


class _FakeMicp:
    """``ao.solve`` for method micp: an incumbent at the first limit, certified at a longer one."""

    def __init__(self, scn):
        self.chain = detour_chain(scn)
        self.limits = []

    def __call__(self, scenario, *, time_limit, method, **_):
        assert method == "micp"
        self.limits.append(time_limit)
        certified = len(self.limits) > 1
        return ao.Result("micp", ao.Status.OPTIMAL if certified else ao.Status.TIMEOUT, self.chain,
                         ao.evaluate(scenario, self.chain), {}, {"certified": certified}, "fake")


def test_an_incumbent_is_solved_again_with_a_longer_limit(monkeypatch):
    scn = wall_scenario()
    fake = _FakeMicp(scn)
    monkeypatch.setattr(_teachers.ao, "solve", fake)
    rec = solve_teacher(scn, "communication", TeacherSettings(time_limit_s=2.0))
    assert fake.limits == [2.0, 2.0 * _teachers._RETRY_FACTOR]
    assert rec["certified"] is True and rec["retried"] is True and len(rec["tries"]) == 2


def test_an_entry_cached_uncertified_without_the_retry_is_solved_again(monkeypatch, tmp_path):
    scn = wall_scenario()
    settings = TeacherSettings(time_limit_s=2.0)
    fake = _FakeMicp(scn)
    monkeypatch.setattr(_teachers.ao, "solve", fake)
    first = build_teachers([scn], "communication", settings=settings, cache_dir=tmp_path, workers=1, progress=False)
    assert first[0].info["certified"] is True and len(fake.limits) == 2
    # make the cached entry look like one written before the retry: uncertified, no "retried"
    side = next(tmp_path.glob("teachers/*.json"))
    meta = json.loads(side.read_text())
    meta["certified"] = False
    del meta["retried"]
    side.write_text(json.dumps(meta))
    fake.limits.clear()
    again = build_teachers([scn], "communication", settings=settings, cache_dir=tmp_path, workers=1, progress=False)
    assert len(fake.limits) == 2 and again[0].info["certified"] is True
    # a certified entry is read, not solved
    fake.limits.clear()
    build_teachers([scn], "communication", settings=settings, cache_dir=tmp_path, workers=1, progress=False)
    assert fake.limits == []
    np.testing.assert_allclose(again[0].relays, detour_chain(scn)[1:-1])


def test_the_incumbent_is_kept_when_the_longer_solve_fails(monkeypatch):
    scn = wall_scenario()
    fake = _FakeMicp(scn)

    def failing_second(scenario, *, time_limit, method, **kw):
        if fake.limits:
            fake.limits.append(time_limit)
            raise RuntimeError("the solver crashed")
        return fake(scenario, time_limit=time_limit, method=method, **kw)

    monkeypatch.setattr(_teachers.ao, "solve", failing_second)
    rec = solve_teacher(scn, "communication", TeacherSettings(time_limit_s=2.0))
    assert fake.limits == [2.0, 2.0 * _teachers._RETRY_FACTOR]
    assert rec["relays"] is not None and rec["certified"] is False and rec["retried"] is True
    assert any(t["status"] == "error" for t in rec["tries"])
