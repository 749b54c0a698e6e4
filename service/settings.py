"""Service settings from the environment (prefix CADLOC_) and the command line (pydantic-settings).

Sizes in bytes, times in seconds, counts in items."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    return Path.home() / ".local" / "share" / "cadloc"


class Settings(BaseSettings):
    """`database_url` defaults to SQLite in `data_dir`."""

    model_config = SettingsConfigDict(env_prefix="CADLOC_")

    data_dir: Path = default_data_dir()
    database_url: str | None = None
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    # request bodies, enforced while they stream (before any is parsed)
    max_json_bytes: int = Field(8 * 1024 * 1024, gt=0)  # any non-multipart body
    max_request_bytes: int = Field(512 * 1024 * 1024, gt=0)  # a whole multipart upload
    max_upload_bytes: int = Field(50 * 1024 * 1024, gt=0)  # one file of it
    max_files_per_request: int = Field(64, gt=0)
    # counts inside documents
    max_instances: int = Field(1000, gt=0)  # instances in an assembly, poses in an observation
    max_observations: int = Field(100, gt=0)  # Poses documents in one correction request
    max_measurements: int = Field(100_000, gt=0)  # measurements in one request
    max_map_pixels: int = Field(16_000_000, gt=0)  # a robot map's width x height, checked before decoding
    max_time_jump: float = Field(3600.0, gt=0)  # s a measurement may be ahead of its robot's clock
    # work
    extract_timeout: float = Field(120.0, gt=0)
    extract_memory_mb: int = Field(4096, gt=0)
    kernel_workers: int = Field(2, gt=0)  # kernel children at once (uploads and batches together)
    kernel_queue: int = Field(8, ge=0)  # uploads waiting for one; past that 503
    correction_workers: int = Field(2, gt=0)  # correction processes
    correction_queue: int = Field(64, ge=0)  # corrections waiting for one; past that 503
    correction_nice: int = Field(5, ge=0, le=19)  # the workers' niceness: the event loop comes first
    batch_workers: int = Field(2, gt=0)  # jobs run at once (their files still go through the kernel pool)
    max_pending_jobs: int = Field(64, gt=0)  # queued or running jobs; past that 503
    snapshot_every: int = Field(1000, gt=0)  # measurements between a robot's filter snapshots
    preload_cranfield: bool = True
    dask_scheduler: str | None = None  # e.g. tcp://10.0.0.5:8786: batches run there
    # keys provisioned as hashes: "read:<sha256 hex>,write:<sha256 hex>" (a container has no shell)
    api_keys: str = ""

    def url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.data_dir / 'cadloc.sqlite3'}"
