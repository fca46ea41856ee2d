"""Draw the house from layers.toml: the layer table of docs/architecture.md and the picture in
README.md, each between its `<!-- layers:... -->` markers. `python tools/layers.py` rewrites
them; `--check` only says whether they are current (tests/test_structure.py runs the check)."""

from __future__ import annotations

import sys
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def layers(root: Path = ROOT) -> list[dict]:
    with open(root / "layers.toml", "rb") as fh:
        return tomllib.load(fh)["layer"]


def table(rows: list[dict]) -> str:
    """The rule as a table: each layer, what lives there, what it may import."""
    out = ["| layer | what | may import |", "|---|---|---|"]
    for r in rows:
        paths = ", ".join(f"`{p}`" for p in r["paths"])
        may = ", ".join(f"`{p}`" for p in r["may_import"]) or "—"
        out.append(f"| {paths} | {r['what']} | {may} |")
    return "\n".join(out)


def picture(rows: list[dict]) -> str:
    """The house floor by floor, the top floor first: a layer imports only from below it."""
    width = max(len(r["paths"][0]) for r in rows)
    out = ["```text"]
    for r in reversed(rows):
        out.append(f"{r['paths'][0]:<{width}}  {r['short']}")
    out.append("```")
    return "\n".join(out)


def splice(text: str, name: str, body: str, where: str) -> str:
    start, end = f"<!-- layers:{name} -->", f"<!-- /layers:{name} -->"
    if start not in text or end not in text:
        raise SystemExit(f"tools/layers.py: {where} has no {start} ... {end} block")
    head, rest = text.split(start, 1)
    return head + start + "\n" + body + "\n" + end + rest.split(end, 1)[1]


def rendered(root: Path = ROOT) -> dict[Path, str]:
    rows = layers(root)
    arch, readme = root / "docs" / "architecture.md", root / "README.md"
    return {
        arch: splice(arch.read_text(), "table", table(rows), "docs/architecture.md"),
        readme: splice(readme.read_text(), "picture", picture(rows), "README.md"),
    }


def main(argv: list[str]) -> int:
    stale = [p for p, text in rendered().items() if p.read_text() != text]
    if "--check" in argv:
        for p in stale:
            print(
                f"{p.relative_to(ROOT)} is not drawn from layers.toml: run python tools/layers.py"
            )
        return 1 if stale else 0
    for p, text in rendered().items():
        p.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
