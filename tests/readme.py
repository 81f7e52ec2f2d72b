"""The code blocks of README.md, for tests/test_readme.py and .ci/run (which runs command 2 verbatim)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"
_BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.MULTILINE | re.DOTALL)


def readme_blocks(language: str, file: Path = README) -> list[str]:
    """Every fenced code block of ``language`` ("bash", "python") in ``file`` (README.md), in order."""
    return [body for lang, body in _BLOCK.findall(file.read_text()) if lang == language]


def readme_commands() -> list[str]:
    """Every shell command of the README's bash blocks, continuation lines joined, comments dropped."""
    commands = []
    for block in readme_blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line and not line.startswith("#"):
                commands.append(re.sub(r"\s+", " ", line))
    return commands
