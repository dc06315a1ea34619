"""`cil-torchrl experiment`'s cell options default to ExperimentConfig's fields (written once,
there), and a sweep's leave them unset so a grid file's values apply."""

from __future__ import annotations

import argparse
import dataclasses

from cil_torchrl.cli.experiment import add_cell_options, cell_settings
from cil_torchrl.pipeline import ExperimentConfig

FIELDS = {
    f.name: f.default
    for f in dataclasses.fields(ExperimentConfig)
    if f.default is not dataclasses.MISSING
}


def test_experiment_defaults_are_the_config_fields():
    parser = argparse.ArgumentParser()
    add_cell_options(parser)
    settings = cell_settings(parser.parse_args([]))
    settings.pop("brake_light")  # an env argument, not a field
    assert settings.pop("seeds") is None  # None: the config's own default seeds
    assert settings.pop("baseline_options") == {}
    for name, value in settings.items():
        expected = FIELDS[name]
        assert (tuple(value) if isinstance(value, list) else value) == expected, name
    assert ExperimentConfig(**settings) == ExperimentConfig()


def test_the_help_names_the_field_default(capsys):
    parser = argparse.ArgumentParser()
    add_cell_options(parser)
    text = " ".join(parser.format_help().split())
    assert f"expert episodes per training seed (default: {FIELDS['episodes']})" in text
    assert f"hidden widths (default: {','.join(map(str, FIELDS['hidden']))})" in text
    assert f"learning rate (default: {FIELDS['lr']:g})" in text


def test_a_sweep_leaves_them_unset():
    parser = argparse.ArgumentParser()
    add_cell_options(parser, defaults=False)
    assert cell_settings(parser.parse_args([])) == {"progress": True}
