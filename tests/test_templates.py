"""The C templates (pvtol/contract/templates.py): filled strictly, and every shipped template by its real path."""

import importlib
from pathlib import Path

import pytest

from derive import pipeline
from derive.emit import batch_kernels
from pvtol.contract import templates
from pvtol.contract.assumptions import DEFAULT_ASSUMPTIONS, DEFAULT_DESIGN
from pvtol.contract.templates import CTemplate, TemplateError
from pvtol.engines import flight_code

ROOT = Path(__file__).resolve().parent.parent
FLIGHT_TEMPLATES = ROOT / "pvtol" / "engines" / "templates" / "flight"
EMIT_TEMPLATES = ROOT / "derive" / "emit" / "templates"


def test_a_missing_placeholder_raises_naming_it_and_the_file():
    t = CTemplate("void step_${TAG}(double c[${N_CS}]);\n", "derive/emit/templates/step.in.c")
    with pytest.raises(
        TemplateError,
        match=r"derive/emit/templates/step\.in\.c: no value for the placeholder\(s\) "
        r"N_CS$",
    ):
        t.fill(TAG="adrc")


def test_several_missing_placeholders_are_named_in_order():
    t = CTemplate("${B} ${A} ${B} $C", "t.in.c")
    with pytest.raises(TemplateError, match=r"t\.in\.c: no value for the placeholder\(s\) B, A, C$"):
        t.fill()


def test_an_unused_value_raises_naming_it_and_the_file():
    t = CTemplate("void step_${TAG}(void);\n", "flight.in.h")
    with pytest.raises(TemplateError, match=r"flight\.in\.h: no placeholder for the value\(s\) N_CW, N_K$"):
        t.fill(TAG="adrc", N_K=3, N_CW=1)


def test_missing_and_unused_are_reported_together():
    with pytest.raises(
        TemplateError,
        match=r"x\.in\.c: no value for the placeholder\(s\) TAG; no placeholder for "
        r"the value\(s\) tag$",
    ):
        CTemplate("${TAG}", "x.in.c").fill(tag="adrc")


def test_a_template_without_placeholders_and_values_passes():
    text = "static inline int one(void) { return 1; }\n"
    assert CTemplate(text, "one.in.c").fill() == text


def test_a_literal_dollar_is_two():
    assert CTemplate('puts("$$${TAG} costs $$5");', "d.in.c").fill(TAG="adrc") == 'puts("$adrc costs $5");'


def test_a_lone_dollar_raises_naming_the_file_and_where():
    with pytest.raises(TemplateError, match=r"d\.in\.c: a '\$' that starts no placeholder at line 2, column 7"):
        CTemplate('int x;\nputs("$ 5");\n', "d.in.c")


def test_both_placeholder_forms_and_values_put_in_as_they_are():
    t = CTemplate("${RUN_SETUP}    step_${TAG}_sampled($ARGS);\n", "loop.in.c")
    inner = "    long run[${LANES}];\n"  # a value is not read for placeholders
    assert t.fill(RUN_SETUP=inner, TAG="smc", ARGS=4) == "    long run[${LANES}];\n    step_smc_sampled(4);\n"
    assert t.placeholders == ("RUN_SETUP", "TAG", "ARGS")


def test_read_names_the_template_by_its_path(tmp_path):
    path = tmp_path / "k.in.c"
    path.write_text("${N}\n")
    t = CTemplate.read(path)
    assert t.name == str(path) and t.fill(N=2) == "2\n"
    with pytest.raises(TemplateError, match="k.in.c: no value"):
        t.fill()


@pytest.fixture
def filled(monkeypatch):
    """{template name: how often it was filled} while the test runs (every fill of CTemplate recorded)."""
    seen = {}
    fill = CTemplate.fill

    def recording(self, **values):
        seen[Path(self.name).name] = seen.get(Path(self.name).name, 0) + 1
        return fill(self, **values)

    monkeypatch.setattr(templates.CTemplate, "fill", recording)
    return seen


def _shipped(directory: Path) -> set:
    names = {p.name for p in directory.iterdir() if p.name.endswith((".in.c", ".in.h"))}
    for name in names:
        CTemplate.read(directory / name)  # every $ of each is a placeholder or $$
    return names


@pytest.mark.parametrize("discretization, precision", [("forward-euler", "double"), ("zoh", "single")])
def test_every_flight_template_is_filled_by_the_export(filled, tmp_path, discretization, precision):
    ex = flight_code.export("adrc", 0.01, tmp_path, discretization=discretization, precision=precision)
    assert filled == {name: 1 for name in _shipped(FLIGHT_TEMPLATES)}
    for key in ("header", "source", "example"):
        assert "${" not in ex.files[key].read_text()


def test_every_emitter_template_is_filled_by_the_derivation(filled):
    """``make derive``'s path in this process: the emitter's module (whose fixed pieces are filled at import) loaded
    afresh, then every file of generated/ rendered; each template of derive/emit/templates filled, none left over."""
    importlib.reload(batch_kernels)
    files = pipeline.render(DEFAULT_ASSUMPTIONS, DEFAULT_DESIGN)
    assert set(filled) == _shipped(EMIT_TEMPLATES)
    c_files = [name for name in files if name.endswith((".c", ".h"))]
    assert any(name.startswith("batch_") for name in c_files) and "wind.c" in c_files
    for name in c_files:
        assert b"${" not in files[name], name
