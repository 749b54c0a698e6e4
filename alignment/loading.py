"""Features for an Assembly's part references, read from a folder of STEP files (the CLI's use case)."""

from __future__ import annotations

from pathlib import Path

from cadloc.cad.features import ExtractOptions
from cadloc.cad.model import PartFeatures, Pose
from cadloc.cad.sandbox import extract_file

from .errors import PartsUnavailable, UnknownPart
from .model import Assembly


def load_assembly_parts(assembly: Assembly, parts_dir: str | None) -> dict[str, PartFeatures]:
    """Features (with meshes, in metres) for every part reference of the assembly: a STEP file name in
    `parts_dir` (default the working directory), or a part id, product or instance name found in one of
    its STEP files. The kernel runs in a limited child process for each file."""
    folder = Path(parts_dir) if parts_dir else Path(".")
    if parts_dir and not folder.is_dir():
        raise PartsUnavailable(f"{parts_dir}: no such directory")
    options = ExtractOptions(mesh=True)
    found: dict[str, PartFeatures] = {}
    index: dict[str, PartFeatures] | None = None
    for ref in sorted(set(assembly.parts.values())):
        path = folder / ref
        if path.is_file():
            parts = extract_file(path, options)
            if len(parts) != 1:
                raise PartsUnavailable(
                    f"{path}: holds {len(parts)} parts; name one single-part STEP file per "
                    "instance, or refer to the parts by id"
                )
            found[ref] = parts[0]
            continue
        if index is None:
            index = {}
            for f in sorted(folder.glob("*.st*p")):
                for p in extract_file(f, options):
                    for key in (p.id, p.product, p.name):
                        index.setdefault(key, p)
        if ref not in index:
            raise UnknownPart(f"Part '{ref}' is neither a STEP file in {folder} nor a part in one.")
        found[ref] = index[ref]
    return found


def assembly_from_step(
    path: str | Path, base: str | None = None, mesh: bool = True
) -> tuple[Assembly, dict[str, PartFeatures]]:
    """An Assembly seeded from an assembly STEP file (`seed.assembly_from_parts`: instances by their
    unique names, designed placements, the inferred sequence) and its parts' features by part id.
    The kernel runs in a limited child process."""
    from .seed import assembly_from_parts

    parts = extract_file(path, ExtractOptions(mesh=mesh))
    assembly = assembly_from_parts(parts, base=base, name=Path(path).stem)
    return assembly, {p.id: p for p in parts}


def experiment_inputs(
    assembly: Assembly, parts: dict[str, PartFeatures]
) -> tuple[dict[str, PartFeatures], list[tuple[str, str, Pose]], list[tuple[str, tuple[str, ...]]]]:
    """What `experiment.run_experiment` takes, from a seeded assembly: features by part id, instances
    (name, part id, designed world pose) and the sequence."""
    by_id = {p.id: p for p in parts.values()}
    instances = [(name, ref, by_id[ref].placement) for name, ref in assembly.parts.items()]
    return by_id, instances, list(assembly.sequence)
