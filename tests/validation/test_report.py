"""The report: self-contained HTML with every section, results.json, summary.md, checks computed."""

import dataclasses
import json

import pytest

from validation.report import make_report, write_results
from validation.results import Check, make_check


@pytest.fixture(scope="module")
def report(tiny_scene, tiny_results, tmp_path_factory):
    _, cache = tiny_results
    return make_report(tiny_scene, tmp_path_factory.mktemp("report"), cache=cache, workers=1, progress=False,
                       studies=False)


def test_writes_three_files(report):
    assert report.html.is_file() and report.results_json.is_file() and report.summary_md.is_file()


def test_html_is_self_contained_with_every_section(report):
    text = report.html.read_text()
    for n in range(1, 9):
        assert f"<h2>{n} " in text
    assert "data:image/png;base64," in text
    assert 'src="http' not in text and "<script" not in text


def test_missing_study_is_a_note_not_a_crash(report):
    text = report.html.read_text()
    assert "Accuracy study: not run" in text and "Hard cases: not run" in text


def test_summary_lists_checks_with_verdicts(report):
    assert report.checks
    assert "| verdict |" in report.summary and ("PASS" in report.summary or "FAIL" in report.summary)


def test_results_json_has_checks(report):
    data = json.loads(report.results_json.read_text())
    assert len(data["checks"]) == len(report.checks)
    assert all({"value", "tolerance", "relation", "passed"} <= set(c) for c in data["checks"])


def _strict(text):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_results_json_is_strict_json_with_nulls(report, tiny_results, tmp_path):
    _strict(report.results_json.read_text())  # JavaScript's JSON.parse accepts only strict JSON
    results, _ = tiny_results
    nan_case = dataclasses.replace(results.packs[0], bulk=float("nan"), shear=float("inf"))
    path = write_results(dataclasses.replace(results, packs=(nan_case,)), tmp_path)
    data = _strict(path.read_text())
    assert data["packs"][0]["bulk"] is None and data["packs"][0]["shear"] is None
    assert "not computed" in data["schema"]["null"]


def test_results_to_json_is_strict(tiny_results):
    results, _ = tiny_results
    _strict(results.to_json())


def test_check_verdict_is_computed():
    assert make_check("s", "x", 0.5, 1.0).verdict == "PASS"
    assert make_check("s", "x", 2.0, 1.0).verdict == "FAIL"
    assert make_check("s", "x", 2.0, 1.0, ">=").verdict == "PASS"
    assert make_check("s", "x", None, 1.0).verdict == "N/A"
    assert isinstance(make_check("s", "x", float("nan"), 1.0), Check)


def test_a_failing_study_is_recorded_not_raised(monkeypatch, tiny_scene, tmp_path):
    from validation import studies
    from validation.pipeline import pack_cases
    from validation.scenes import resolve_effects

    def boom(*args, **kwargs):
        raise RuntimeError("kernel exploded")

    for name in ("fcc_wave_study", "fixed_network_study", "accuracy_study", "hard_cases"):
        monkeypatch.setattr(studies, name, boom)
    names = ("fcc", "fixed_network", "accuracy", "hard")
    options = resolve_effects(tiny_scene)
    r = studies.run_studies(tiny_scene, options, pack_cases(tiny_scene, options), (), None, None, tmp_path, names=names)
    assert r.requested == names
    for key in names:
        assert getattr(r, key) is None and "kernel exploded" in r.errors[key]


# ---- the report as a reader meets it ----------------------------------------------------------------------------
def _figures(monkeypatch, results, out):
    """Every matplotlib figure the report draws (captured before it is encoded)."""
    import validation.report as report

    figs = []
    real = report._img

    def keep(fig, alt="figure"):
        figs.append((alt, [(a.get_title() or fig.get_suptitle(), a.get_xlabel(), a.get_ylabel(), a.get_label())
                           for a in fig.axes]))
        return real(fig, alt)

    monkeypatch.setattr(report, "_img", keep)
    report.write_report(results, out)
    return figs


@pytest.fixture(scope="module")
def studied(tiny_scene, tiny_results, tmp_path_factory):
    from validation.pipeline import run

    _, cache = tiny_results
    scene = tiny_scene.with_preset(hydrate_pack_size=50, hydrate_saturations=[0.0, 0.3])
    return run(scene, cache=cache, workers=1, progress=False, out=tmp_path_factory.mktemp("studied"),
               studies=("fcc", "fixed_network", "hydrate", "unsaturated", "grid"))


def test_every_figure_has_a_title_and_axis_units(studied, monkeypatch, tmp_path):
    figs = _figures(monkeypatch, studied, tmp_path)
    assert len(figs) >= 9  # sections 1-5 (with the column picture), 8-10
    for alt, axes in figs:
        for title, xlabel, ylabel, label in axes:
            if label == "<colorbar>":
                assert "[" in ylabel, (alt, ylabel)
                continue
            assert title, (alt, xlabel, ylabel)
            for text in (xlabel, ylabel):
                assert "[" in text and "]" in text, (alt, text)


def test_the_column_is_drawn_to_a_depth_axis(studied, monkeypatch, tmp_path):
    figs = dict(_figures(monkeypatch, studied, tmp_path))
    axes = figs["the columns coloured by shear-wave speed"]
    assert [a[2] for a in axes if a[3] != "<colorbar>"] == ["depth [m]"] * len(studied.columns)


def test_executive_summary_opens_the_report(studied, tmp_path):
    from validation.report import write_report

    text = write_report(studied, tmp_path).html.read_text()
    top = text[text.index("<h2>Executive summary</h2>"):text.index("<h2>1 EMT")]
    n = len(studied.checks)
    assert f"Checks: {sum(c.passed is True for c in studied.checks)} of {n} pass" in top
    assert "Law (frictionless packs): K = " in top and "MPa (p / " in top and ")^0." in top
    assert "Outside the calibrated range: the frictionless column at 0-" in top
    assert "Calibrated: a continuum elastic law of glass grains" in top
    assert text.index("<h2>Executive summary</h2>") < text.index("<h2>1 EMT") < text.index("<h2>Provenance</h2>")


def test_no_unexplained_gap_in_a_table(tiny_results, tmp_path):
    """A model that gives no number at a pack's state says why in the cell; the first receiver has no interval."""
    from validation.report import write_report

    results, _ = tiny_results
    row = results.theory.rows[0]
    gap = dataclasses.replace(row, model_bulk=row.model_bulk | {"pair_fluctuation": float("nan")},
                              model_shear=row.model_shear | {"pair_fluctuation": float("nan")},
                              model_notes={"pair_fluctuation": "not defined: Z = 4.3 < 5.1"})
    res = dataclasses.replace(results, theory=dataclasses.replace(results.theory, rows=(gap,) + results.theory.rows[1:]))
    text = write_report(res, tmp_path).html.read_text()
    assert "<td>—</td>" not in text
    assert "not defined: Z = 4.3 &lt; 5.1" in text and "first receiver: no interval" in text


def test_the_product_describes_no_machine(studied, tmp_path):
    from validation.report import write_report

    text = write_report(studied, tmp_path).html.read_text()
    assert "2-core" not in text and "shared" not in text.lower()


MEASURED_SATURATION = 0.1234
"""A measured S_h [-] to find in the rendered tables (four significant digits: the report's number format)."""


def _with_hydrate(results):
    """The tiny run as if its packs carried the effect 'hydrate': a measured S_h on every case and theory rows
    set against a habit model (values copied from Hertz–Mindlin x 5, only the rendering is under test)."""
    packs = tuple(dataclasses.replace(c, hydrate_saturation=MEASURED_SATURATION) for c in results.packs)
    rows = tuple(dataclasses.replace(r, model_bulk=r.model_bulk | {"hydrate": 5 * r.model_bulk["hertz_mindlin"]},
                                     model_shear=r.model_shear | {"hydrate": 5 * r.model_shear["hertz_mindlin"]},
                                     hydrate_saturation=MEASURED_SATURATION, reference_model="hydrate")
                 for r in results.theory.rows)
    labels = {k: f"{v}, sediment grains alone" for k, v in results.theory.labels.items()}
    labels["hydrate"] = "cementing hydrate at the measured S_h: contact cement"
    theory = dataclasses.replace(results.theory, rows=rows, labels=labels)
    return dataclasses.replace(results, packs=packs, theory=theory)


def test_pack_table_shows_measured_hydrate_saturation_only_with_the_effect(tiny_results):
    from validation.report import section_packs

    results, _ = tiny_results
    assert "<th>S_h</th>" not in section_packs(results)
    text = section_packs(_with_hydrate(results))
    assert "<th>S_h</th>" in text and f"<td>{MEASURED_SATURATION:.4g}</td>" in text


def test_report_from_results_json_shows_the_hydrate_saturation_and_model(tiny_results, tmp_path, capsys):
    from validation.cli import main

    results, _ = tiny_results
    data = _strict(write_results(results, tmp_path / "off").read_text())
    assert all(c["hydrate_saturation"] is None for c in data["packs"])
    path = write_results(_with_hydrate(results), tmp_path / "on")
    data = _strict(path.read_text())
    assert all(c["hydrate_saturation"] == MEASURED_SATURATION for c in data["packs"])
    assert main(["report", "--from", str(path), "--out", str(tmp_path / "again"), "-q"]) == 0
    capsys.readouterr()
    text = (tmp_path / "again" / "report.html").read_text()
    assert "<th>S_h</th>" in text and f"<td>{MEASURED_SATURATION:.4g}</td>" in text
    top = text[text.index("<h2>Executive summary</h2>"):text.index("<h2>1 EMT")]
    assert "packs against the EMT of cementing hydrate at the measured S_h: contact cement" in top
    table = text[text.index("Theory / pack ratio"):]
    assert "The hydrate model is the one the packs are set against" in table
    first = table.index("<td>cementing hydrate at the measured S_h: contact cement</td>")
    assert first < table.index("<td>Hertz–Mindlin (no slip), sediment grains alone</td>")  # the reference first
