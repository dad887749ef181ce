import math

import pytest

from auv_sim.vehicle import coefficients as C


def test_shipped_sets_load():
    assert {"prestero-appb", "prestero-ch4", "paper-table-1", "prestero-table-9.3"} <= set(C.available())
    for name in C.available():
        cs = C.load(name)
        assert cs.name == name
        for key, entry in cs.entries.items():
            assert math.isfinite(entry.value) and entry.units and entry.source, key


def test_appb_and_ch4_differ_where_prestero_adjusted():
    a, c = C.load("prestero-appb"), C.load("prestero-ch4")
    diff = {k for k in a.entries if a[k] != c[k]}
    assert diff == {"Y_vv", "K_pp", "K_pdot", "M_qq", "N_rr"}


def _doc(**values):
    base = C.load("prestero-table-9.3")
    vals = {k: {"value": e.value, "units": e.units, "source": e.source} for k, e in base.entries.items()}
    vals.update(values)
    return {"set": {"name": "t", "kind": "linear", "description": "d", "source": "s"}, "values": vals}


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["values"].pop("Z_w"), "missing field(s): Z_w"),
    (lambda d: d["values"].update(Z_bogus={"value": 1.0, "units": "kg", "source": "x"}), "unknown field(s)"),
    (lambda d: d["values"]["M_q"].update(value="fast"), "'M_q': value must be a number"),
    (lambda d: d["values"]["M_q"].update(value=float("nan")), "'M_q': value must be finite"),
    (lambda d: d["values"]["M_q"].update(value=float("inf")), "'M_q': value must be finite"),
    (lambda d: d["values"]["M_q"].update(units="kg"), "'M_q': units 'kg'"),
    (lambda d: d["values"]["M_q"].pop("source"), "'M_q' must be a table"),
    (lambda d: d["set"].update(kind="quantum"), "kind 'quantum' unknown"),
])
def test_bad_documents_name_the_field_and_file(mutate, message, tmp_path):
    doc = _doc()
    mutate(doc)
    with pytest.raises(C.CoefficientError, match=message.replace("(", r"\(").replace(")", r"\)")) as e:
        C.parse(doc, tmp_path / "bad.toml")
    assert "bad.toml" in str(e.value)


def test_malformed_toml_and_unknown_name(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[set\nname = 1")
    with pytest.raises(C.CoefficientError, match="broken.toml: malformed TOML"):
        C.load(p)
    with pytest.raises(C.CoefficientError, match="unknown coefficient set 'remus-9000'"):
        C.load("remus-9000")


def test_scaling_returns_new_set_and_leaves_original():
    cs = C.load()
    up = cs.scaled("hydrodynamic", 1.3)
    assert up is not cs and up.name == "prestero-appb*hydrodynamicx1.3"
    assert up["M_uw"] == pytest.approx(1.3 * cs["M_uw"])
    assert up["Z_wdot"] == pytest.approx(1.3 * cs["Z_wdot"])
    assert up["m"] == cs["m"] and up["X_prop"] == cs["X_prop"] and up["W"] == cs["W"]
    assert cs["M_uw"] == 24.0
    with pytest.raises(C.CoefficientError, match="unknown coefficient group 'hydro'"):
        cs.scaled("hydro", 1.3)
    with pytest.raises(C.CoefficientError, match="must be finite"):
        cs.scaled("fins", float("nan"))
