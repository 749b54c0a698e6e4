"""Service settings from the environment (prefix CADLOC_) and the command line (pydantic-settings)."""

from __future__ import annotations

from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    return Path.home() / ".local" / "share" / "cadloc"


class Settings(BaseSettings):
    """`database_url` defaults to SQLite in `data_dir`; limits in bytes, files and seconds."""

    model_config = SettingsConfigDict(env_prefix="CADLOC_")

    data_dir: Path = default_data_dir()
    database_url: str | None = None
    host: str = "127.0.0.1"
    port: int = 8000
    max_upload_bytes: int = 50 * 1024 * 1024
    max_files_per_request: int = 64
    max_json_bytes: int = 8 * 1024 * 1024  # a JSON request body
    max_instances: int = 1000  # instances in an assembly, poses in a request
    max_measurements: int = 100_000  # measurements in one request
    extract_timeout: float = 120.0
    extract_memory_mb: int = 4096
    preload_cranfield: bool = True
    batch_workers: int = 2
    dask_scheduler: str | None = None  # e.g. tcp://10.0.0.5:8786: batches run there
    # keys provisioned as hashes: "read:<sha256 hex>,write:<sha256 hex>" (a container has no shell)
    api_keys: str = ""

    def url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.data_dir / 'cadloc.sqlite3'}"
