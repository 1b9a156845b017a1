"""Speed scenarios (docs/model.md, "Scenarios")."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from model.profiles import ProfileError, load_table, profile_from_dict, ramp, steady, steps

DYNO = Path(__file__).resolve().parents[2] / "configs" / "profiles" / "dyno_like_speed.csv"


def test_thesis_ramp_fig_3_1():
    p = ramp(700, 4000, 600)
    np.testing.assert_allclose(p.speed([0, 300, 600]), [700, 2350, 4000])
    assert p.duration_s == 600


def test_steps_are_right_continuous_and_know_their_step_times():
    p = steps([0, 5, 10], [1000, 2500, 1500], 20)
    np.testing.assert_allclose(p.speed([0, 4.999, 5, 7, 10, 19]), [1000, 1000, 2500, 2500, 1500, 1500])
    assert p.step_times_s == (5.0, 10.0)
    smooth = steps([0, 5], [1000, 2000], 10, transition_s=1.0)
    assert smooth.speed(5.5) == pytest.approx(1500)


def test_shipped_dyno_profile_loads_and_matches_thesis_description():
    p = load_table(DYNO)
    assert p.duration_s == 600
    n, t = p.speeds_rpm, p.times_s
    assert 780 <= n.min() and n.max() <= 3020                    # 800-3000 rpm
    assert np.all(n[t <= 40] < 1800)                               # below 1800 rpm for 0-40 s
    assert np.all(n[(t >= 250) & (t <= 350)] < 1500)               # below 1500 in 250-350 s
    assert np.all(n[t >= 360] > 1800)                              # above 1800 in 360-600 s
    assert "RECONSTRUCTED" in DYNO.read_text().splitlines()[0]


def test_table_from_parquet_equals_csv(tmp_path):
    frame = pd.read_csv(DYNO, comment="#")
    frame.to_parquet(tmp_path / "p.parquet")
    a, b = load_table(DYNO), load_table(tmp_path / "p.parquet")
    np.testing.assert_array_equal(a.speeds_rpm, b.speeds_rpm)


@pytest.mark.parametrize("spec,pattern", [
    ({"kind": "rampe"}, r"did you mean 'ramp'"),
    ({"kind": "ramp", "start_rpm": 0, "end_rpm": 10}, r"profile.duration_s: missing"),
    ({"kind": "ramp", "start_rpm": 0, "end_rpm": 10, "duration_s": 5, "speed": 1}, r"profile.speed: unknown key"),
    ({"kind": "table", "path": "nope.csv"}, r"nope.csv does not exist"),
    ({"kind": "steps", "times_s": [1, 2], "speeds_rpm": [1, 2], "duration_s": 3}, r"must start at 0"),
    ({"kind": "steady", "speeds_rpm": []}, r"non-empty"),
])
def test_bad_profiles_name_the_key(tmp_path, spec, pattern):
    with pytest.raises(ProfileError, match=pattern):
        profile_from_dict(spec, base_dir=tmp_path)


def test_table_missing_column(tmp_path):
    (tmp_path / "x.csv").write_text("t,n\n0,1\n1,2\n")
    with pytest.raises(ProfileError, match=r"lacks column\(s\) \['engine_speed_rpm', 'time_s'\]"):
        load_table(tmp_path / "x.csv")


def test_steady():
    assert steady([800, 1600]).speeds_rpm == (800.0, 1600.0)
