"""Griffe extension for the API pages: the project's docstrings rendered as Markdown.

taichidem's docstrings follow the numpy layout loosely: ``Parameters`` / ``Returns`` sections whose items
are either ``name : type`` with an indented description or ``name: description`` on one line, free
paragraphs after a section, Sphinx roles (``:class:`Scene```), literal blocks after ``::`` and the odd
reStructuredText table. A strict numpy parser loses the one-line descriptions and swallows the
paragraphs after a section, so the pages render every docstring as Markdown (``docstring_style: null``)
after this extension has rewritten those constructs:

* a section header (``Parameters`` over a dashed line) becomes a bold paragraph, its items bullets with
  the name in code, and the section ends at the first paragraph that is not an item;
* Sphinx roles become code spans (``:class:`~taichidem.Scene``` -> ``Scene``);
* ``text::`` before an indented block becomes ``text:`` (the indented block is a code block);
* a reStructuredText simple table (``===  ===`` rules) becomes a fenced text block;
* a ``[`` that follows ``] `` is escaped: ``lo, hi [m]`` after ``[lo, hi]`` would otherwise be a
  reference-style link (``[a] [b]``) that ``mkdocs build --strict`` reports as unresolved.

Nothing in the text is dropped or reworded.
"""
from __future__ import annotations

import re

import griffe

_SECTIONS = {"parameters", "returns", "raises", "attributes", "yields", "other parameters", "warns",
             "keyword arguments", "methods", "see also", "notes", "examples", "references"}
_ITEM_SECTIONS = {"parameters", "returns", "raises", "attributes", "yields", "other parameters", "warns",
                  "keyword arguments", "methods"}
_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|data|attr|mod|obj|exc|const|ref):`~?([^`]+)`")
_ITEM = re.compile(r"^([A-Za-z_*][\w*]*(?:\s*,\s*[A-Za-z_*][\w*]*)*)\s*(:)(.*)$")
_SECOND_BRACKET = re.compile(r"(?<=\]) \[")
_RST_RULE = re.compile(r"^\s*=+(\s+=+)+\s*$")


def _markdown(text: str) -> str:
    text = _ROLE.sub(lambda m: f"``{m.group(1)}``", text)
    lines = text.split("\n")
    out: list[str] = []
    section = None
    i = 0
    rst_rules = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if _RST_RULE.match(line):                               # reST simple table: a fenced block
            if rst_rules == 0:
                out.append("```text")
            out.append(line)
            rst_rules += 1
            if rst_rules == 3:
                out.append("```")
                rst_rules = 0
            i += 1
            continue
        if rst_rules:
            out.append(line)
            i += 1
            continue
        if line.strip() and re.fullmatch(r"\s*-{3,}\s*", nxt) and line.strip().lower() in _SECTIONS:
            section = line.strip().lower()
            out += ["", f"**{line.strip()}**", ""]
            i += 2
            continue
        if line.rstrip().endswith("::") and not line.strip().startswith(".."):
            line = line.rstrip()[:-1]
        if section in _ITEM_SECTIONS and line.strip() and not line.startswith((" ", "\t")):
            m = _ITEM.match(line)
            prev_blank = not out or not out[-1].strip()
            if m:
                rest = m.group(3).strip()
                out.append(f"* ``{m.group(1)}``" + (f": {rest}" if rest else ""))
                i += 1
                continue
            if section in ("returns", "raises", "yields") and not prev_blank:
                out.append(f"* {line.strip()}")
                i += 1
                continue
            if section in ("returns", "raises", "yields") and prev_blank and out and out[-1] == "":
                # a first (or further) return item: a type line such as ``float [m]``
                if len(out) >= 2 and out[-2].startswith("**"):
                    out.append(f"* {line.strip()}")
                    i += 1
                    continue
            section = None                                    # a free paragraph ends the section
        if section in _ITEM_SECTIONS and line.startswith((" ", "\t")) and line.strip():
            if out and out[-1].startswith("* "):
                out[-1] += "  "                               # a line break after the item's name/type
            out.append("    " + line.strip())                 # continuation of the item above
            i += 1
            continue
        out.append(line)
        i += 1
    return _SECOND_BRACKET.sub(r" \\[", "\n".join(out))


class UnitBrackets(griffe.Extension):
    def on_object(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _markdown(obj.docstring.value)
