"""Every pydantic model of calibtool derives from the one strict base and rejects unknown keys."""

from __future__ import annotations

import importlib
import inspect

import pydantic
import pytest

from calibtool.strict import Strict

MODEL_MODULES = (
    "calibtool.config",
    "calibtool.frontend.settings",
    "calibtool.solver.settings",
    "calibtool.sim.specs",
    "calibtool.grr.study",
)


def _models() -> list[type[pydantic.BaseModel]]:
    found = []
    for name in MODEL_MODULES:
        module = importlib.import_module(name)
        found += [
            obj
            for obj in vars(module).values()
            if inspect.isclass(obj) and issubclass(obj, pydantic.BaseModel) and obj.__module__ == name
        ]
    return found


def test_every_model_is_strict_and_frozen() -> None:
    models = _models()
    assert len(models) > 20
    for model in models:
        assert issubclass(model, Strict), model
        assert model.model_config.get("extra") == "forbid", model
        assert model.model_config.get("frozen") is True, model


def test_a_subclass_adds_settings_without_losing_strictness() -> None:
    class Named(Strict):
        model_config = pydantic.ConfigDict(coerce_numbers_to_str=True)
        name: str

    assert Named.model_validate({"name": 7}).name == "7"
    with pytest.raises(pydantic.ValidationError, match="nmae"):
        Named.model_validate({"name": "a", "nmae": "b"})
