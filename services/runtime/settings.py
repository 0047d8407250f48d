"""The settings every service shares; each service subclasses it once.

Sources, highest first: CLI flags, ``HAPTICFLOW_<SERVICE>_*`` environment variables, the
service's TOML file in ``deploy/services/`` and the defaults here.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, TypeVar

from pydantic import Field
from pydantic_settings import (
    BaseSettings,
    CliApp,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from services.runtime.session import DEPLOY

SERVICE_CONFIG_DIR = DEPLOY / "services"
S = TypeVar("S", bound="ServiceSettings")


class ServiceSettings(BaseSettings):
    model_config = SettingsConfigDict(
        extra="forbid",
        cli_kebab_case=True,
        cli_implicit_flags=True,
        cli_avoid_json=True,
        env_prefix="HAPTICFLOW_",
        env_nested_delimiter="__",
        validate_default=True,
    )

    cell: str = Field(
        default="cell0", max_length=128, pattern=r"^([A-Za-z0-9_\-]+|\*)$", description="Cell served, or *."
    )  # max_length as Message.cell: a longer one would start and fail every publication
    zenoh: str = Field(default="client", description="Zenoh profile name in deploy/zenoh or a json5 path.")
    connect: list[str] = Field(default_factory=list, description="Override the profile's endpoints.")
    log_level: str = "INFO"
    max_cells: int = Field(
        default=1024,
        ge=1,
        description="Serving *: cells held at once; a message for one more is rejected (cell_limit)"
        " until a held cell has been idle idle_cell_s.",
    )
    idle_cell_s: float = Field(
        default=30.0, gt=0, description="Serving *: a cell with no message for this long is forgotten."
    )

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        return (init_settings, env_settings, TomlConfigSettingsSource(settings_cls))


def settings_config(service: str) -> SettingsConfigDict:
    """The per-service part of a settings class's ``model_config``."""
    return SettingsConfigDict(
        env_prefix=f"HAPTICFLOW_{service.upper()}_",
        toml_file=SERVICE_CONFIG_DIR / f"{service}.toml",
        cli_prog_name=f"hapticflow serve {service}",
    )


def parse_settings(cls: type[S], argv: Sequence[str] | None, **overrides: Any) -> S:
    """Build the settings from the CLI (argv), env and TOML; validated, or a clear error."""
    settings = CliApp.run(cls, cli_args=list(argv) if argv is not None else [], **overrides)
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    return settings
