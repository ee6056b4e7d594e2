"""docs/RESULTS.md is assembled in one place: rerunning one report keeps the other reports' sections."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))  # scripts, not a package: they import their modules by name

from results_page import POINT_MASS, STUMP_TRACKS, TITLES, assemble, sections, write_section  # noqa: E402


def test_rewriting_one_section_keeps_the_other_in_its_place(tmp_path: Path) -> None:
    page = tmp_path / "RESULTS.md"
    write_section(page, [STUMP_TRACKS, "", "stump tracks, first", ""])
    write_section(page, [POINT_MASS, "", "point mass, first", ""])
    assert page.read_text() == f"{POINT_MASS}\n\npoint mass, first\n\n{STUMP_TRACKS}\n\nstump tracks, first\n"
    write_section(page, [STUMP_TRACKS, "", "stump tracks, again", ""])
    write_section(page, [POINT_MASS, "", "point mass, again", ""])
    assert page.read_text() == f"{POINT_MASS}\n\npoint mass, again\n\n{STUMP_TRACKS}\n\nstump tracks, again\n"


def test_a_section_the_page_does_not_know_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        write_section(tmp_path / "RESULTS.md", ["# Something else", ""])


def test_the_committed_page_is_its_sections_in_order() -> None:
    page = (ROOT / "docs" / "RESULTS.md").read_text()
    assert list(sections(page)) == list(TITLES)
    assert assemble(sections(page)) == page


def test_the_stump_tracks_report_keeps_the_point_mass_section(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import reproduce_stump_tracks

    point_mass = f"{POINT_MASS}\n\nthe Point Mass section, as the other report wrote it\n"
    (tmp_path / "RESULTS.md").write_text(assemble({POINT_MASS: point_mass, STUMP_TRACKS: f"{STUMP_TRACKS}\n\nold\n"}))
    monkeypatch.chdir(tmp_path)  # no records here: the section says so, and nothing is plotted
    monkeypatch.setattr(sys, "argv", ["reproduce_stump_tracks.py", "--out", str(tmp_path)])
    reproduce_stump_tracks.main()
    written = sections((tmp_path / "RESULTS.md").read_text())
    assert written[POINT_MASS] == point_mass
    assert "old" not in written[STUMP_TRACKS] and "No records yet" in written[STUMP_TRACKS]
