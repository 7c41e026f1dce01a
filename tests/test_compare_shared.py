"""compare refuses two sessions that share readings (review 3, finding 14).

compare takes A and B as independent measurements (C = C_A + C_B, u_comb = √(u_A² + u_B²)).
Its refusal of "the same readings" was all-or-nothing: a session resumed or copied and partly
measured again (2 stops re-measured of 540) shares all its other readings with the original
and was compared as independent ("unchanged", χ² 0.0 on 33 dof, p = 1). Now every reading has
a key (station, segment, point, distance, time: reports/data.py ``reading_keys``) and a pair
sharing more than 1 % of the smaller session's readings is refused in one line (exit 2) unless
``--allow-shared-readings``, which compares them and says what they share.

Truth: the sessions are built here from journal records whose shared readings are known by
construction (a copy of A's records with 2 distances measured again); two sessions of
independent simulated readings share none.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from tests.test_lack_of_fit_u import records, solved_and_mapped

DAY = 86400.0
STARTED = 1796112000.0  # 2026-12-01T08:00:00Z (epoch s)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("shared")
    first = records(11, STARTED, wave=False)
    again = [dict(r) for r in first]  # the same run, 2 readings measured again
    readings = [j for j, r in enumerate(again) if r["type"] == "reading"]
    for j in readings[100:102]:
        again[j]["distance"] += 0.0004  # another reading of the same stop: 0.4 µm off
    rng = np.random.default_rng(14)

    def sharing(k: int) -> list[dict]:  # A's run with all but k readings measured again
        out = [dict(r) for r in first]
        for j in readings[k:]:
            out[j]["distance"] += float(rng.normal(0.0, 2e-4))  # 0.2 µm: another reading
        return out

    return {"a": solved_and_mapped(folder / "a.h5", first),
            # 3 of 648 (0.46 %) and 10 of 648 (1.54 %) shared: either side of the 1 % limit
            "below": solved_and_mapped(folder / "below.h5", sharing(3)),
            "above": solved_and_mapped(folder / "above.h5", sharing(10)),
            # 7 of 648 (1.08 %): just above the limit (review 6, SH1: 0.011 compared it)
            "just_above": solved_and_mapped(folder / "just_above.h5", sharing(7)),
            "again": solved_and_mapped(folder / "again.h5", again),
            "other": solved_and_mapped(folder / "other.h5",
                                       records(12, STARTED + 7 * DAY, wave=False)),
            "n": len(readings)}


def compare(capsys, *args) -> tuple[int, str, str]:
    """``volmap compare ARGS`` through the CLI's entry point: (exit status, stdout, stderr)."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["compare", *(str(a) for a in args)])
    out, err = capsys.readouterr()
    return int(info.value.code or 0), out, err


def test_sessions_sharing_readings_are_refused_unless_allowed(sessions, capsys) -> None:
    """Planted: check_independent without the shared-readings check (as before the fix): the
    pair sharing 646 of 648 readings is compared, exit 0 — the first assertion fails."""
    a, again, n = sessions["a"], sessions["again"], sessions["n"]
    code, out, err = compare(capsys, a, again)
    assert code == 2 and out == "", (code, out, err)
    assert err == (f"volmap: error: {a} and {again} share {n - 2} of their {n} and {n} "
                   f"readings ({(n - 2) / n * 100:.3g} % of the smaller; station, segment, "
                   "point, distance and time equal): the comparison takes them as independent "
                   "measurements (u_comb = sqrt(u_A^2 + u_B^2)), which maps sharing more than "
                   "1% of their readings are not; give maps of different runs, or "
                   "--allow-shared-readings to compare them as if independent\n"), err
    # allowed: compared, and the overlap stated in the verdict line and the JSON
    code, out, err = compare(capsys, a, again, "--allow-shared-readings")
    assert code in (0, 1) and err == "", (code, err)
    assert (f"; A and B share {n - 2} of their {n} and {n} readings" in out.splitlines()[0]
            and "false-alarm rates are upper bounds" in out), out
    code, out, _ = compare(capsys, a, again, "--allow-shared-readings", "--json")
    shared = json.loads(out)["shared_readings"]
    assert (shared["shared"], shared["readings_a"], shared["readings_b"]) == (n - 2, n, n)


def test_independent_sessions_share_no_reading(sessions, capsys) -> None:
    """Two runs (independent readings) are compared without the option and share none: the
    check does not refuse what it should not."""
    code, out, err = compare(capsys, sessions["a"], sessions["other"], "--json")
    assert code in (0, 1) and err == "", err
    shared = json.loads(out)["shared_readings"]
    assert shared["shared"] == 0 and shared["statement"] == "", shared
    code, out, _ = compare(capsys, sessions["a"], sessions["other"])
    assert "share" not in out.splitlines()[0], out


def test_the_limit_is_1_percent_of_the_readings(sessions, capsys) -> None:
    """3 shared readings of 648 (0.46 %) are compared without the option, 10 (1.54 %) are
    refused: the limit lies between. Planted: SHARED_READINGS_LIMIT 0.001 refuses the first,
    0.05 compares the second: either fails here."""
    n = sessions["n"]
    assert n == 648, n  # the fractions above
    code, out, err = compare(capsys, sessions["a"], sessions["below"], "--json")
    assert code in (0, 1) and err == "", err
    shared = json.loads(out)["shared_readings"]
    assert shared["shared"] == 3 and shared["fraction"] == pytest.approx(3 / n), shared
    code, out, err = compare(capsys, sessions["a"], sessions["above"])
    assert code == 2 and out == "", (code, out, err)
    assert f"share 10 of their {n} and {n} readings (1.54 % of the smaller" in err, err


def test_just_above_the_limit_is_refused(sessions, capsys) -> None:
    """7 shared readings of 648 (1.08 %): more than 1 %, refused (review 6, SH1)."""
    code, out, err = compare(capsys, sessions["a"], sessions["just_above"])
    assert code == 2 and out == "", (code, out, err)
    assert "share 7 of their 648 and 648 readings (1.08 % of the smaller" in err, err


def test_the_shared_fraction_is_of_the_smaller_session() -> None:
    """A session of 1000 readings and one of 100 sharing 5: 5 % of the smaller, over the
    limit, although 0.5 % of the larger (review 6, CP2: the larger's count let it through)."""
    from types import SimpleNamespace

    from reports.compare import SHARED_READINGS_LIMIT, shared_readings

    big = SimpleNamespace(reading_keys={f"k{i}" for i in range(1000)})
    small = SimpleNamespace(reading_keys={f"k{i}" for i in range(995, 1095)})
    for a, b in ((big, small), (small, big)):
        got = shared_readings(a, b)
        assert got["shared"] == 5 and got["fraction"] == pytest.approx(0.05, abs=1e-15)
        assert got["fraction"] > SHARED_READINGS_LIMIT
    assert shared_readings(big, SimpleNamespace(reading_keys=set())) is None
