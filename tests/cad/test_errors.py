"""Bad input: specific errors, one sentence naming the file; the sandbox survives the kernel."""

import pytest

from cadloc.cad import errors
from cadloc.cad.features import extract_step_bytes
from cadloc.cad.sandbox import extract_file, extract_sandboxed

from .builders import plate_with_holes, to_step


@pytest.fixture(scope="module")
def good_step(tmp_path_factory):
    return to_step(tmp_path_factory.mktemp("good"), plate_with_holes()).read_bytes()


@pytest.mark.parametrize(
    "data, error",
    [
        (b"", errors.EmptyStepFile),
        (b"   \n\n", errors.EmptyStepFile),
        (bytes(range(256)) * 8, errors.NotStepFile),
        (b"solid cube\nfacet normal 0 0 1\nendsolid\n", errors.NotStepFile),
    ],
)
def test_not_a_step_file(data, error):
    with pytest.raises(error) as info:
        extract_step_bytes(data, "upload.step")
    assert str(info.value).startswith("upload.step: ")


def test_truncated_step(good_step):
    with pytest.raises(errors.TruncatedStepFile, match="truncated"):
        extract_step_bytes(good_step[: len(good_step) // 2], "half.step")


def test_step_without_a_solid(tmp_path):
    from build123d import Rectangle

    data = to_step(tmp_path, Rectangle(10, 20), name="face").read_bytes()
    with pytest.raises(errors.NoSolidError, match="no solid"):
        extract_step_bytes(data, "face.step")


def test_garbage_between_valid_framing_is_rejected_by_the_kernel():
    data = b"ISO-10303-21;\nHEADER;\nthis is not a header\nENDSEC;\nEND-ISO-10303-21;\n"
    with pytest.raises((errors.StepReadError, errors.NoSolidError)):
        extract_step_bytes(data, "junk.step")


def test_missing_path():
    with pytest.raises(errors.StepFileNotFound, match="/no/such/file.step"):
        extract_file("/no/such/file.step")


def test_sandbox_gives_the_same_features(good_step):
    (local,) = extract_step_bytes(good_step, "p.step")
    (remote,) = extract_sandboxed(good_step, "p.step")
    assert remote.to_dict(mesh=True) == local.to_dict(mesh=True)


def test_sandbox_passes_input_errors_through():
    with pytest.raises(errors.NotStepFile, match="x.step"):
        extract_sandboxed(b"hello", "x.step")


def test_sandbox_turns_a_hang_into_a_timeout(good_step):
    with pytest.raises(errors.KernelTimeout, match="within 0.05 s"):
        extract_sandboxed(good_step, "slow.step", timeout=0.05)


def test_sandbox_turns_a_dying_kernel_into_an_error(good_step):
    # 150 MB of address space is not enough to load the kernel: the child dies, the caller lives.
    with pytest.raises((errors.KernelMemoryError, errors.KernelCrash)):
        extract_sandboxed(good_step, "big.step", memory_mb=150)
    # and the next file goes through
    assert extract_sandboxed(good_step, "p.step")[0].holes
