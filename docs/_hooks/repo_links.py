"""mkdocs hook: links from a page to repository files outside ``docs/`` become plain text.

Pages such as the gallery's link to the example scripts (``[`examples/seed001_blade.py`](../../examples/seed001_blade.py)``),
which works where the repository is browsed but has no target in the built site. A link whose target
leaves ``docs/`` and exists in the repository is replaced by its text (which names the file); a link to
a file that does not exist is left alone, so ``mkdocs build --strict`` still reports it.
"""
from __future__ import annotations

import os
import re

_LINK = re.compile(r"(?<!!)\[([^\]\n]+)\]\(([^)\s#]+)(#[^)\s]*)?\)")


def on_page_markdown(markdown, page, config, files):
    docs = os.path.abspath(config["docs_dir"])
    root = os.path.dirname(docs)
    here = os.path.dirname(os.path.join(docs, page.file.src_path))

    def sub(m):
        target = m.group(2)
        if "://" in target or target.startswith(("mailto:", "/")):
            return m.group(0)
        path = os.path.normpath(os.path.join(here, target))
        if os.path.commonpath([path, docs]) != docs and os.path.commonpath([path, root]) == root \
                and os.path.exists(path):
            return m.group(1)
        return m.group(0)

    return _LINK.sub(sub, markdown)
