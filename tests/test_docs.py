"""The documentation stands alone and stays true to the code: every CLI option documented,
every link resolvable, nothing pointing outside the repository, a short README."""

import re
from pathlib import Path

import pytest

from evaluate.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "CHANGELOG.md"]


def _options(parser) -> set[str]:
    found = {s for action in parser._actions for s in action.option_strings if s.startswith("--")}
    for action in parser._actions:
        if isinstance(action.choices, dict):  # subcommands
            for sub in action.choices.values():
                found |= _options(sub)
    return found - {"--help"}


def test_every_psp3_eval_option_and_command_is_in_the_cli_page():
    page = (ROOT / "docs" / "cli.md").read_text()
    parser = build_parser()
    missing = [o for o in sorted(_options(parser)) if f"`{o}" not in page]
    assert not missing, f"docs/cli.md does not document {missing}"
    commands = next(a for a in parser._actions if a.dest == "command").choices
    assert all(f"`{c}`" in page for c in commands)


def test_every_psp3_train_option_is_in_the_cli_page():
    from controllers.rl.train import build_parser as train_parser

    page = (ROOT / "docs" / "cli.md").read_text()
    missing = [o for o in sorted(_options(train_parser())) if f"`{o}" not in page]
    assert not missing, f"docs/cli.md does not document {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_links_resolve_and_nothing_points_outside_the_repository(page):
    text = page.read_text()
    assert "../shared" not in text and "DESIGN.md" not in text
    for target in re.findall(r"\]\(([^)#\s]+)", text):
        if not re.match(r"[a-z]+://", target):
            assert (page.parent / target).exists(), f"{page.name} links to a missing {target}"


def test_no_source_file_cites_a_file_outside_the_repository():
    offenders = [str(p.relative_to(ROOT)) for folder in ("psp3_gym", "controllers", "evaluate", "benchmarks", "examples")
                 for p in (ROOT / folder).rglob("*.py") if re.search(r"DESIGN\.md|\.\./shared", p.read_text())]
    assert not offenders


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150
