"""``report.html``: ``dob bench``'s report as one self-contained page.

The Markdown of ``report.md`` is converted with Python-Markdown (its ``tables``
extension) and every figure the report names (``![name](file.png)``) is embedded as a
base64 ``data:image/png`` URI, so the page needs no other file and no network: it can be
mailed or attached as it is. The style sheet is inline; the page has no script.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Mapping
from pathlib import Path

import markdown

from dob_env.errors import ConfigError

__all__ = ["STYLE", "report_html"]

#: The page's inline style sheet (wide tables scroll instead of overflowing the page).
STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2em auto;
       max-width: 1400px; padding: 0 1.5em; color: #1b1b1b; line-height: 1.45; }
h1 { border-bottom: 2px solid #444; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #bbb; padding-bottom: .15em; margin-top: 2em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; display: block;
        overflow-x: auto; }
th, td { border: 1px solid #c8c8c8; padding: .3em .6em; text-align: left; vertical-align: top; }
th { background: #eef1f5; }
tr:nth-child(even) td { background: #fafafa; }
code { background: #f1f1f1; padding: 0 .25em; border-radius: 3px; }
img { max-width: 100%; height: auto; display: block; margin: 1em 0; border: 1px solid #ddd; }
"""

_IMG = re.compile(r'<img alt="([^"]*)" src="([^"]+)"')


def report_html(markdown_text: str, figures: Mapping[str, Path], *, title: str = "report") -> str:
    """The page of ``markdown_text`` with the PNGs it names embedded.

    Parameters
    ----------
    markdown_text : str
        The report's Markdown (``report.md``).
    figures : mapping of str to Path
        The written files (``{key: path}``, as :func:`train.bench.report.write_outputs` collects
        them); an image the Markdown names is looked up by file name among their PNGs.
    title : str
        The page's title.

    Returns
    -------
    str
        A complete HTML document with no external resource.

    Raises
    ------
    ConfigError
        ``--out``: the Markdown names an image that is not among ``figures``.
    """
    body = markdown.markdown(markdown_text, extensions=["tables"], output_format="html")
    pngs = {p.name: p for p in figures.values() if Path(p).suffix == ".png"}

    def embed(match: re.Match) -> str:
        alt, src = match.group(1), match.group(2)
        path = pngs.get(src)
        if path is None:
            raise ConfigError("out", f"the report names a figure {src!r} that was not written")
        data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
        return f'<img alt="{alt}" src="data:image/png;base64,{data}"'

    body = _IMG.sub(embed, body)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n"
        f"<body>\n{body}\n</body>\n</html>\n"
    )
