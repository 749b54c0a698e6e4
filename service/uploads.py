"""multipart/form-data uploads, parsed as they stream (python-multipart's parser) into the blob
store's staging area: a file over `max_upload_bytes`, or more than `max_files_per_request` files,
stops the upload when the limit is crossed, and what was staged is removed."""

from __future__ import annotations

from dataclasses import dataclass, field

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect, Request

from .edge import BodyTooLarge, too_large
from .settings import Settings
from .storage.blobs import BlobStore, Staged
from .storage.errors import TooLarge, Unprocessable

FIELD = "files"
MAX_OTHER_FIELD_BYTES = 64 * 1024  # a non-file form field is read and dropped, up to this


@dataclass
class _State:
    blobs: BlobStore
    max_bytes: int
    max_files: int
    files: list[Staged] = field(default_factory=list)
    header_field: bytearray = field(default_factory=bytearray)
    header_value: bytearray = field(default_factory=bytearray)
    headers: dict[str, str] = field(default_factory=dict)
    current: Staged | None = None
    other_bytes: int = 0
    error: Exception | None = None

    def on_part_begin(self) -> None:
        self.headers = {}

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self.header_field += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self.header_value += data[start:end]

    def on_header_end(self) -> None:
        self.headers[self.header_field.decode("latin-1").lower()] = self.header_value.decode("latin-1")
        self.header_field.clear()
        self.header_value.clear()

    def on_headers_finished(self) -> None:
        _, params = parse_options_header(self.headers.get("content-disposition", ""))
        name = params.get(b"name", b"").decode("utf-8", "replace")
        filename = params.get(b"filename")
        self.current = None
        self.other_bytes = 0
        if name != FIELD:
            return
        if filename is None:
            raise Unprocessable(f"Each '{FIELD}' part must be a file (with a filename), not a text field.")
        if len(self.files) >= self.max_files:
            raise TooLarge(f"At most {self.max_files} files per request.")
        fname = (filename or b"upload.step").decode("utf-8", "replace").replace("\\", "/").rsplit("/", 1)[-1]
        self.current = self.blobs.stage(fname[:256] or "upload.step")
        self.files.append(self.current)

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        if self.current is None:
            self.other_bytes += end - start
            if self.other_bytes > MAX_OTHER_FIELD_BYTES:
                raise TooLarge(f"A form field other than '{FIELD}' is larger than {MAX_OTHER_FIELD_BYTES} bytes.")
            return
        if self.current.size + (end - start) > self.max_bytes:
            raise TooLarge(f"'{self.current.name}' is larger than the {self.max_bytes} byte upload limit.")
        self.current.write(data[start:end])

    def on_part_end(self) -> None:
        if self.current is not None:
            self.current.close()
        self.current = None


async def receive_files(request: Request, blobs: BlobStore, settings: Settings) -> list[Staged]:
    """The request's `files` parts, staged (hashed) and closed; the caller commits or discards them."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype.lower() != b"multipart/form-data" or not params.get(b"boundary"):
        raise Unprocessable(f"The body must be multipart/form-data with one or more '{FIELD}' file fields.")
    st = _State(blobs, settings.max_upload_bytes, settings.max_files_per_request)
    callbacks = {
        "on_part_begin": st.on_part_begin,
        "on_header_field": st.on_header_field,
        "on_header_value": st.on_header_value,
        "on_header_end": st.on_header_end,
        "on_headers_finished": st.on_headers_finished,
        "on_part_data": st.on_part_data,
        "on_part_end": st.on_part_end,
    }
    try:
        parser = MultipartParser(params[b"boundary"], callbacks)  # type: ignore[arg-type]
        async for chunk in request.stream():
            if chunk:
                parser.write(chunk)
        parser.finalize()
    except BodyTooLarge as exc:
        discard(blobs, st.files)
        raise TooLarge(too_large(exc.limit, "an upload")) from None
    except (MultipartParseError, ValueError) as exc:
        discard(blobs, st.files)
        raise Unprocessable(f"The multipart body is malformed: {exc}.") from None
    except (TooLarge, Unprocessable, ClientDisconnect):
        discard(blobs, st.files)
        raise
    if not st.files:
        raise Unprocessable(f"The upload has no '{FIELD}' file field.")
    for f in st.files:
        f.close()
    return st.files


def discard(blobs: BlobStore, files: list[Staged]) -> None:
    for f in files:
        blobs.discard(f)
