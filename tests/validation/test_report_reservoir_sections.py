"""The report's reservoir sections: hydrate habits and dissociation, unsaturated column, grid blocks (tables, figures,
computed checks; a failing study is a reported item, never a crash)."""

import pytest

from validation.report import make_report
from validation.scenes import SceneError, load_scene, parse_scene

RESERVOIR_STUDIES = ("hydrate", "unsaturated", "grid")
SECTIONS = {"8 hydrate": "<h2>8 Hydrate-bearing sediments</h2>", "9 unsaturated": "<h2>9 Unsaturated sediments</h2>",
            "10 grid": "<h2>10 Grid blocks</h2>"}
HYDRATE_KNOBS = dict(hydrate_pack_size=50, hydrate_saturations=[0.0, 0.3])
"""A 50-grain frame at two saturations: the habit study in a few seconds (CI time)."""


def _section(text, title):
    start = text.index(title)
    end = text.find("<h2>", start + len(title))
    return text[start:end]


@pytest.fixture(scope="module")
def reservoir_report(tiny_scene, tiny_results, tmp_path_factory):
    _, cache = tiny_results
    scene = tiny_scene.with_preset(**HYDRATE_KNOBS)
    return make_report(scene, tmp_path_factory.mktemp("reservoir_report"), cache=cache, workers=1, progress=False,
                       studies=RESERVOIR_STUDIES)


def test_reservoir_sections_appear_with_a_table_and_a_figure(reservoir_report):
    text = reservoir_report.html.read_text()
    for title in SECTIONS.values():
        sec = _section(text, title)
        assert "<table>" in sec and "data:image/png;base64," in sec, title


def test_summary_section_follows_the_new_sections(reservoir_report):
    from validation.report import SECTIONS as ALL_SECTIONS

    assert f"<h2>{len(ALL_SECTIONS) + 1} Summary of checks</h2>" in reservoir_report.html.read_text()


def test_reservoir_checks_are_in_the_summary_and_evaluated(reservoir_report):
    for section in SECTIONS:
        mine = [c for c in reservoir_report.checks if c.section == section]
        assert mine, section
        assert all(c.passed is not None for c in mine), [c for c in mine if c.passed is None]
        assert f"| {section} |" in reservoir_report.summary


def test_grid_check_counts_flagged_cells(reservoir_report):
    names = [c.name for c in reservoir_report.checks if c.section == "10 grid"]
    assert any("flagged cells get NaN and are counted" in n for n in names)


def test_hydrate_section_has_a_table_per_habit_with_a_row_per_saturation(reservoir_report):
    from validation.studies import HYDRATE_HABITS

    sec = _section(reservoir_report.html.read_text(), SECTIONS["8 hydrate"])
    tables = sec.split("<table>")[1:1 + len(HYDRATE_HABITS)]
    for habit, table in zip(HYDRATE_HABITS, tables):
        assert f"<p>{habit}:</p>" in sec
        assert table.count("<tr>") == 1 + len(HYDRATE_KNOBS["hydrate_saturations"]), habit   # header + rows


def test_a_failing_reservoir_study_is_a_reported_item(tiny_scene, tiny_results, tmp_path, monkeypatch):
    from validation import studies

    def boom(*args, **kwargs):
        raise RuntimeError("hydrate kernel exploded")

    monkeypatch.setattr(studies, "hydrate_study", boom)
    _, cache = tiny_results
    rep = make_report(tiny_scene, tmp_path, cache=cache, workers=1, progress=False, studies=("hydrate",))
    sec = _section(rep.html.read_text(), SECTIONS["8 hydrate"])
    assert "hydrate kernel exploded" in sec
    mine = [c for c in rep.checks if c.section == "8 hydrate"]
    assert mine and all(c.verdict == "N/A" for c in mine)


def test_unknown_study_name_is_rejected(tiny_scene, tmp_path):
    from validation import studies
    from validation.scenes import resolve_effects

    with pytest.raises(ValueError, match="unknown"):
        studies.run_studies(tiny_scene, resolve_effects(tiny_scene), [], (), None, None, tmp_path, names=("hydrat",))


def test_presets_size_the_hydrate_study():
    quick, standard = load_scene("quick").preset, load_scene("standard").preset
    assert len(quick.hydrate_saturations) < len(standard.hydrate_saturations)
    assert quick.hydrate_pack_size <= standard.hydrate_pack_size


def test_hydrate_saturation_outside_range_is_a_scene_error():
    d = load_scene("quick").to_dict()
    d["preset"]["hydrate_saturations"] = [0.0, 0.7]
    with pytest.raises(SceneError, match=r"preset.hydrate_saturations\[1\]"):
        parse_scene(d)


def test_empty_hydrate_saturations_is_a_scene_error():
    d = load_scene("quick").to_dict()
    d["preset"]["hydrate_saturations"] = []
    with pytest.raises(SceneError, match="non-empty"):
        parse_scene(d)
