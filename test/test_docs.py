"""The documentation a newcomer reads: a short README that links every page, links that resolve, and the facts
the pages state about the code (topics, node parameters) checked against the code's own tables.

The README is also read by CI for its test command, so it must name ``make test``.
"""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
#: [text](target) and ![alt](target); a target in angle brackets or with a title is not used here
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _links(path: Path) -> list[str]:
    """The link targets of a Markdown file, outside fenced code blocks and inline code."""
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    return LINK.findall(text)


def _relative(target: str) -> bool:
    return not re.match(r"[a-z][a-z0-9+.-]*:", target)   # http:, https:, mailto: ...


def test_readme_is_short():
    lines = README.read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines; the rest belongs in docs/"


def test_readme_names_the_test_command():
    text = README.read_text()
    assert re.search(r"^make test\b", text, flags=re.M), "README.md must give `make test` (CI reads its test command)"


def test_every_relative_link_points_to_an_existing_file_without_an_anchor():
    broken = []
    for path in [README, *PAGES]:
        for target in filter(_relative, _links(path)):
            if "#" in target:
                broken.append(f"{path.relative_to(ROOT)}: {target} (an anchor: headings change, link the page)")
            elif not (path.parent / target).exists():
                broken.append(f"{path.relative_to(ROOT)}: {target} (no such file)")
    assert broken == [], "\n".join(broken)


def test_the_link_check_sees_links():
    # the checks above would pass on a README whose links the pattern missed: it must find the pages' links
    assert "docs/ros-interface.md" in _links(README)
    assert "figures/tvsc_ur5_arm.png" in _links(DOCS / "own-arm.md")


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(ROOT / target).resolve() for target in filter(_relative, _links(README))}
    unlinked = [str(page.relative_to(ROOT)) for page in PAGES if page.resolve() not in linked]
    assert unlinked == [], f"docs pages the README does not link: {unlinked}"


def test_the_interface_pages_name_every_topic_and_node_parameter():
    from vsc_ros.ros import interface
    from vsc_ros.ros.node_parameters import NODE_PARAMETERS

    page = (DOCS / "ros-interface.md").read_text()
    readme = README.read_text()
    topics = [interface.JOINT_STATES, interface.REFERENCE, interface.EFFORT_COMMAND,
              interface.EFFORT_COMMANDS_ROS2_CONTROL, interface.APPLIED_EFFORT, interface.RUN_INFO, interface.CLOCK,
              interface.DIAGNOSTICS, interface.signals_topic("<controller>"), f"{interface.MANAGER_NODE}/switches"]
    for topic in topics:
        assert f"`{topic}`" in page, f"docs/ros-interface.md has no row for {topic}"
        assert f"`{topic}`" in readme, f"README.md's interface table has no row for {topic}"
    missing = [f"{role}: {name}" for role, parameters in NODE_PARAMETERS.items() for name in parameters
               if f"| `{name}` |" not in page]
    assert missing == [], f"docs/ros-interface.md does not list these node parameters: {missing}"
