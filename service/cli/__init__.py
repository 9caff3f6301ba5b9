"""The `nutmon` command: `main` parses the command line and runs one verb; each verb's module imports
only what that verb needs.

May import anything of nutmon.
"""

from nutmon.service.cli.main import VERBS, build_parser, main, verb_module, verbs_needed

__all__ = ["VERBS", "build_parser", "main", "verb_module", "verbs_needed"]
