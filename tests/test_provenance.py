"""Every output says what made it: versions of jaxdamper, jax, diffrax and the config."""

import json
from importlib import metadata

import jaxdamper as jd
from jaxdamper.cli import main


def test_version_flag_names_the_installed_versions(capsys):
    assert main(["--version"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"jaxdamper {metadata.version('jaxdamper')} ")
    for pkg in ("jax", "diffrax", "equinox"):
        assert f"{pkg} {metadata.version(pkg)}" in line


def test_simulate_csv_has_a_provenance_sidecar(tmp_path):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--model", "algebraic", "--set", "d=6e-4", "--n-save", "11",
                 "--out", str(out)]) == 0
    assert out.read_text().splitlines()[0] == "t,y,ydot,force"  # the CSV stays plain
    meta = json.loads((tmp_path / "run.csv.meta.json").read_text())
    assert meta["versions"]["jaxdamper"] == jd.__version__
    assert meta["versions"]["diffrax"] == metadata.version("diffrax")
    assert meta["config"]["model"] == "algebraic" and meta["config"]["set"] == ["d=6e-4"]
    assert len(meta["config_digest"]) == 16


def test_config_digest_depends_on_the_config_only():
    from jaxdamper.provenance import config_digest

    assert config_digest({"a": 1, "b": [2, 3]}) == config_digest({"b": [2, 3], "a": 1})
    assert config_digest({"a": 1}) != config_digest({"a": 2})


def test_constraints_pins_equal_the_declared_floors():
    """ci/constraints-min.txt (the floors CI tests) pins every pyproject floor, at that floor."""
    import pathlib
    import re
    import tomllib

    root = pathlib.Path(__file__).resolve().parents[1]
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        reqs += extra
    floors = {}
    for r in reqs:
        m = re.match(r"([A-Za-z0-9_.-]+)(\[[^]]*\])?\s*>=\s*([0-9][^,;\s]*)", r)
        if m:
            floors[m.group(1).lower()] = m.group(3)
    pins = {}
    for line in (root / "ci" / "constraints-min.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.strip().lower()] = version.strip()
    assert {n: pins.get(n) for n in floors} == floors
    assert pins["dask"] == pins["distributed"] == floors["dask"]
