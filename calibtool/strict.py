"""The base of every pydantic model in calibtool: unknown keys are errors, instances are immutable.

A typo such as ``max_rnage_m`` is rejected with the field's name instead of being dropped. This
module imports only pydantic, so every settings module can use it at no import cost.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Strict(BaseModel):
    """Unknown keys are errors (``extra="forbid"``); instances are frozen.

    A subclass may add settings with its own ``model_config``; pydantic merges them with these.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
