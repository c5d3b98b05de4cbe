"""The package keeps one direction of imports (docs/architecture.md), and the check can see it."""

from __future__ import annotations

from pathlib import Path

from import_layers import LAYERS, layer_index, read_imports, unit_of, violations


def test_the_package_keeps_its_layers_and_has_no_cycles() -> None:
    assert violations() == []


def test_every_unit_of_the_package_is_in_a_layer() -> None:
    modules, _ = read_imports()
    assert {unit_of(module) for module in modules} <= set(layer_index())


def test_nothing_below_commands_imports_commands() -> None:
    rank = layer_index()
    _, imports = read_imports()
    upward = sorted(
        f"{i.source}:{i.line}"
        for i in imports
        if unit_of(i.target) == "commands" and rank[unit_of(i.source)] < rank["commands"]
    )
    assert upward == []


#: A package of three layers (bottom, middle, top) to break the rules in.
TOY_LAYERS = (("bottom", ("base",)), ("middle", ("mid",)), ("top", ("app",)))


def _toy(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "toy"
    for name, text in {
        "__init__.py": "",
        "base/__init__.py": "",
        "base/core.py": "VALUE = 1\n_HIDDEN = 2\n",
        "mid/__init__.py": "",
        "mid/use.py": "from toy.base.core import VALUE\n",
        "app/__init__.py": "",
        "app/main.py": "from toy.mid import use\n",
        **files,
    }.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def _check(root: Path) -> list[str]:
    return violations(root, TOY_LAYERS)


def test_a_clean_toy_package_passes(tmp_path: Path) -> None:
    assert _check(_toy(tmp_path, {})) == []


def test_a_lower_layer_importing_a_higher_one_fails_also_inside_a_function(
    tmp_path: Path,
) -> None:
    late = "def later() -> None:\n    from toy.app.main import use\n"
    problems = _check(_toy(tmp_path, {"base/late.py": late}))
    assert any("toy.base.late:2 imports toy.app.main" in p and "'top'" in p for p in problems)


def test_a_type_checking_import_counts(tmp_path: Path) -> None:
    hidden = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from toy.mid import use\n"
    problems = _check(_toy(tmp_path, {"base/typing_only.py": hidden}))
    assert any("toy.base.typing_only:3 imports toy.mid.use" in p for p in problems)


def test_a_cycle_between_units_of_one_layer_fails(tmp_path: Path) -> None:
    layers = (("bottom", ("base", "mid")), ("top", ("app",)))
    root = _toy(tmp_path, {"base/back.py": "import toy.mid.use\n"})
    problems = violations(root, layers)
    assert "import cycle between units: base <-> mid" in problems


def test_a_cycle_between_modules_of_one_unit_fails(tmp_path: Path) -> None:
    files = {"mid/a.py": "from toy.mid import b\n", "mid/b.py": "from toy.mid.a import X\nX = 1\n"}
    problems = _check(_toy(tmp_path, files))
    assert "import cycle between modules: toy.mid.a <-> toy.mid.b" in problems


def test_a_private_name_of_another_module_fails(tmp_path: Path) -> None:
    problems = _check(_toy(tmp_path, {"mid/peek.py": "from toy.base.core import _HIDDEN\n"}))
    assert problems == ["toy.mid.peek:1 imports the private name _HIDDEN of toy.base.core"]


def test_a_unit_in_no_layer_fails(tmp_path: Path) -> None:
    problems = _check(_toy(tmp_path, {"extra.py": "from toy.base.core import VALUE\n"}))
    assert any("unit 'extra' is in no layer" in p for p in problems)


def test_the_layers_run_from_the_model_to_the_cli() -> None:
    names = [name for name, _ in LAYERS]
    rank = layer_index()
    assert names.index("model") < names.index("monitor") < names.index("commands")
    assert rank["report"] < rank["viz"] == rank["regress"] == rank["disturb"] < rank["commands"]
    assert rank["commands"] < rank["cli"]


def test_the_config_sections_import_only_the_foundation() -> None:
    """``config`` assembles the sections of ``settings``, which the monitor and the safeguard
    import too: sections that imported anything but the foundation would bring the cycle
    between config and those packages back."""
    rank = layer_index()
    _, imports = read_imports()
    above = sorted(
        f"{i.source}:{i.line} imports {i.target}"
        for i in imports
        if unit_of(i.source) == "settings" and unit_of(i.target) != "settings"
        if rank[unit_of(i.target)] > rank["errors"]
    )
    assert above == []
