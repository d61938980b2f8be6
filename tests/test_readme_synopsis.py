"""docs/cli.md's command-line synopsis names every option each subcommand's --help has, and no
other; `sweep --help` names every setting --vary takes; docs/architecture.md names every module; the
README's worked examples use options and files that exist."""
import argparse
import re
import shlex
from pathlib import Path

from bridgelift import cli
from bridgelift.fmus import build
from bridgelift.master.variant import SETTINGS

ROOT = Path(__file__).resolve().parents[1]
CLI_DOC = ROOT / "docs" / "cli.md"
ARCHITECTURE_DOC = ROOT / "docs" / "architecture.md"


def _synopsis():
    """{subcommand: set of --options} from docs/cli.md's ``` block after '# The command line'."""
    text = CLI_DOC.read_text().split("# The command line", 1)[1].split("```", 2)[1]
    options, command = {}, None
    for line in text.splitlines():
        m = re.match(r"bridgelift (\S+)", line)
        if m:
            command = m.group(1)
            options.setdefault(command, set())
        if command:
            options[command] |= set(re.findall(r"(?<![\w-])(--?[a-z][a-z0-9-]*)", line[len("bridgelift ") + len(command):]
                                                if m else line))
    return options


def _subparsers():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_cli_doc_synopsis_lists_every_option_of_every_subcommand():
    synopsis = _synopsis()
    for name, sub in _subparsers().items():
        options = {s for a in sub._actions for s in a.option_strings if s not in ("-h", "--help")}
        # an option with a short and a long spelling is listed once, by either
        listed = {frozenset(a.option_strings) for a in sub._actions if a.option_strings and "-h" not in a.option_strings}
        shown = synopsis.get(name)
        assert shown is not None, f"docs/cli.md synopsis has no line for {name}"
        missing = [sorted(o) for o in listed if not o & shown]
        extra = shown - options
        assert not missing and not extra, f"{name}: docs/cli.md lacks {missing}, names {sorted(extra)} it does not take"


def test_sweep_vary_help_names_every_setting():
    vary = next(a for a in _subparsers()["sweep"]._actions if "--vary" in a.option_strings)
    assert [s for s in SETTINGS if s not in vary.help] == []


def test_architecture_doc_names_every_module_of_the_master_and_of_the_bridge():
    section = ARCHITECTURE_DOC.read_text().split("## What each module is for", 1)[1].split("\n## ", 1)[0]
    master, bridge = section.split("in `bridgelift/`", 1)
    for folder, text in (("master", master), ("bridgelift", bridge)):
        modules = sorted(f.name for f in (ROOT / folder).glob("*.py") if f.name != "__init__.py")
        assert [m for m in modules if f"`{m}`" not in text] == [], folder


def test_the_readme_examples_use_commands_and_files_that_exist():
    """Every `$ bridgelift ...` line of the README's examples parses with today's options, and the
    `sed` lines that swap the hydraulics FMU each change exactly one line of the scenario they copy."""
    readme = (ROOT / "README.md").read_text()
    commands = [line[2:] for line in readme.splitlines() if line.startswith("$ bridgelift ")]
    assert len(commands) >= 6, commands
    parser = cli.build_parser()
    for command in commands:
        try:
            parser.parse_args(shlex.split(command)[1:])
        except SystemExit:
            raise AssertionError(f"README: `{command}` is not a valid bridgelift command line") from None
    swaps = re.findall(r"^\$ sed '(s(.)(.*?)\2(.*?)\2)' (\S+) > \S+$", readme, re.M)
    assert len(swaps) >= 3, swaps
    built = [shlex.split(c)[shlex.split(c).index("--out") + 1] for c in commands if c.startswith("bridgelift fmus ")]
    for _, _, old, new, source in swaps:
        assert (ROOT / source).read_text().count(old) == 1, f"README: `{old}` is not one line of {source}"
        fmu = new.split('"')[1]
        # a built-in model, a file in the checkout, or one an earlier `bridgelift fmus --out DIR` writes
        assert (fmu in build.BUILTIN or (ROOT / fmu).is_file()
                or str(Path(fmu).parent) in built), f"README: no FMU {fmu}"
