"""The one YAML loader (model.params.load_yaml): duplicate keys, alias bombs and file text.

Expected values come from the files written here: the line numbers are where the test put the
keys, the node count of the alias bomb is 10**9 by construction (nine levels of ten aliases).
"""
from __future__ import annotations

import resource
import time

import pytest
import yaml

from model.params import MAX_YAML_NODES, ParameterError, load_pump, load_yaml
from pipeline.study import StudyError, load_study, parse_overrides

BOMB = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 10)}]\n" for i in range(8))


def test_duplicate_key_names_the_key_and_both_lines(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("spool:\n  spring_rate: 4000\n  preload: 1\n  spring_rate: 8000\n")
    with pytest.raises(yaml.YAMLError, match=r"duplicate key 'spring_rate' at lines 2 and 4"):
        load_yaml(path)


def test_duplicate_key_in_a_pump_file_is_a_parameter_error(tmp_path, reference_path):
    text = reference_path.read_text()
    path = tmp_path / "pump.yaml"
    path.write_text(text + "\nspool:\n  spring_rate: 1\n")          # a second 'spool' section
    first = 1 + next(i for i, line in enumerate(text.splitlines()) if line.startswith("spool:"))
    with pytest.raises(ParameterError, match=rf"duplicate key 'spool' at lines {first} and "
                                             rf"{len(text.splitlines()) + 2}"):
        load_pump(path)


def test_duplicate_factor_in_a_study_is_a_study_error(doe):
    text = doe.write_study().read_text()
    text = text.replace("  spool.spring_rate:", "  spool.spring_rate:\n    scale: [1, 2]\n  spool.spring_rate:", 1)
    with pytest.raises(StudyError, match="duplicate key 'spool.spring_rate'"):
        load_study(doe.write_study("dup.yaml", text=text))


def test_merge_keys_and_plain_aliases_still_load(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("base: &b {x: 1, y: 2}\nother: {<<: *b, y: 3}\nlist: &l [1, 2]\nagain: *l\n")
    assert load_yaml(path) == {"base": {"x": 1, "y": 2}, "other": {"x": 1, "y": 3}, "list": [1, 2], "again": [1, 2]}


def test_alias_bomb_is_refused_fast_and_small(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)                     # 10**9 scalars once expanded
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(yaml.YAMLError, match=f"more than {MAX_YAML_NODES} nodes"):
        load_yaml(path)
    assert time.perf_counter() - t0 < 1.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 50_000     # kB
    with pytest.raises(StudyError, match="aliases"):                      # the same loader reads --set
        parse_overrides(["description={" + BOMB.replace("\n", ", ") + "}"])


def test_recursive_alias_is_refused(tmp_path):
    path = tmp_path / "rec.yaml"
    path.write_text("a: &a [1, *a]\n")
    with pytest.raises(yaml.YAMLError, match="recursive alias"):
        load_yaml(path)


def test_malformed_pump_file_does_not_echo_its_text(tmp_path):
    path = tmp_path / "secret"
    path.write_text("root:$6$s3cr3tHash:19000:0:99999:7:::\n  *bad: [\n")
    with pytest.raises(ParameterError) as err:
        load_pump(path)
    assert "s3cr3t" not in str(err.value) and "line" in str(err.value)


def test_duplicate_keys_exit_2_naming_the_key_and_both_lines(doe):
    """A pasted second factor line (lines 7 and 9 of the file written here) would drop levels."""
    text = doe.write_study().read_text().replace(
        "  spool.spring_rate:", "  spool.spring_rate:\n    scale: [1, 2]\n  spool.spring_rate:", 1)
    path = doe.write_study("dup.yaml", text=text)
    first = 1 + text.splitlines().index("  spool.spring_rate:")
    done = doe.invoke("validate", path, rc=2)
    assert done.output.count("\n") == 1
    assert f"duplicate key 'spool.spring_rate' at lines {first} and {first + 2}" in done.output


def test_calibration_files_share_the_strict_loader(tmp_path):
    from pipeline.study import read_study_yaml

    path = tmp_path / "cal.yaml"
    path.write_text("name: fit\nstarts: 3\nstarts: 4\n")
    with pytest.raises(StudyError, match="duplicate key 'starts' at lines 2 and 3"):
        read_study_yaml(path, what="calibration")


def test_a_shadow_like_file_given_as_a_pump_is_not_echoed(doe, tmp_path):
    """/etc/shadow parses as a mapping whose first key is its first line (this file imitates it)."""
    secret = tmp_path / "shadow"
    secret.write_text("root:$6$s3cr3tHash:19000:0:99999:7:::\ndaemon:*:19000:0:99999:7:::\n")
    done = doe.invoke("validate", doe.write_study(), "--set", f"pump={secret}", rc=2)
    assert "s3cr3t" not in done.output and "19000" not in done.output and "is this a pump file?" in done.output
