"""What a download or a verification is to handle: the manifest, the chosen files, the space they need.

The manifest is a shipped dataset's, a manifest file or the ``manifest.json`` a mirror publishes;
its sequences are chosen by name or split, and a file the manifest cannot say how to fetch
(no URL) or verify (no size and sha256; for a zip, no size at all) is reported as unpublished
rather than planned.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import requests
import urllib3

from ..catalogue.manifest import (
    MANIFEST_NAME,
    MAX_MANIFEST_BYTES,
    SPLITS,
    FileEntry,
    Manifest,
    load_manifest,
    manifest_from_bytes,
)
from ..errors import OutputError, ParameterError, UnreachableError, UsageError
from ..resources import manifests_dir
from .fetch import new_session, part_path, read_at_most
from .outcomes import FileOutcome, FileStatus


@dataclass(frozen=True)
class FileTask:
    sequence: str
    entry: FileEntry
    target: Path


@dataclass
class Plan:
    manifest: Manifest
    base_urls: list[str]
    tasks: list[FileTask]
    unpublished: list[FileOutcome]

    @property
    def total_bytes(self) -> int:
        """The bytes of the files to fetch; about that many where only a rounded size is published (``exact``)."""
        return sum(t.entry.size_about for t in self.tasks)

    @property
    def exact(self) -> bool:
        """Every size is known to the byte."""
        return all(t.entry.size is not None for t in self.tasks)


# A mirror "URL" that is no URL: a wrong argument (exit 2), not a network failure (exit 1).
_BAD_URL = (requests.exceptions.MissingSchema, requests.exceptions.InvalidSchema, requests.exceptions.InvalidURL)


def mirror_manifest(url: str) -> Manifest:
    """The manifest a mirror publishes at ``URL/manifest.json``."""
    where = f"{url.rstrip('/')}/{MANIFEST_NAME}"
    try:
        with new_session().get(where, timeout=30, stream=True) as response:
            if 400 <= response.status_code < 500:  # the URL names no mirror: a wrong argument
                raise UsageError(
                    f"{where}: HTTP {response.status_code}; a mirror must publish manifest.json at its root"
                )
            if response.status_code != 200:
                raise UnreachableError(f"{where}: HTTP {response.status_code}; the mirror fails now, try again later")
            data = read_at_most(response, MAX_MANIFEST_BYTES + 1)
    except _BAD_URL as exc:
        raise UsageError(f"{url}: not a mirror URL ({type(exc).__name__}); give http(s)://HOST/PATH") from None
    except (requests.RequestException, urllib3.exceptions.HTTPError) as exc:
        raise UnreachableError(
            f"cannot reach the mirror {where} ({type(exc).__name__}); check the URL and the network"
        ) from None
    manifest = manifest_from_bytes(data, where)
    if not manifest.mirrors:
        manifest = Manifest(manifest.dataset, manifest.sequences, (url.rstrip("/"),), manifest.info, where)
    return manifest


def plan(
    dataset: str | Path | None,
    dest: Path,
    *,
    mirror: str | None = None,
    sequences: list[str] | None = None,
    split: str | None = None,
    need_urls: bool = True,
) -> Plan:
    if dataset is None and mirror is None:
        raise ParameterError("dataset", "must be given (marslgpr, cmu-gpr or a manifest file) unless a mirror is")
    if split is not None and split not in SPLITS:
        raise ParameterError("split", f"must be {' or '.join(SPLITS)}, not {split!r}")
    manifest = named_manifest(dataset) if dataset is not None else None
    if mirror is not None:
        served = mirror_manifest(mirror)
        if manifest is not None and served.dataset != manifest.dataset:
            raise UsageError(f"the mirror {mirror} serves {served.dataset!r}, not {manifest.dataset!r}")
        manifest = served
    assert manifest is not None
    unknown = [n for n in sequences or [] if n not in {s.name for s in manifest.sequences}]
    if unknown:
        raise ParameterError(
            "sequences",
            f"must be among those {manifest.source} lists ({', '.join(s.name for s in manifest.sequences)}), "
            f"not {', '.join(map(repr, unknown))}",
        )
    chosen = manifest.select(sequences, split)
    if not chosen:
        raise UsageError(f"{manifest.source}: no sequence matches (split {split})")
    tasks, unpublished = [], []
    for seq in chosen:
        if not seq.files:
            unpublished.append(FileOutcome(seq.name, FileStatus.UNPUBLISHED, _not_listed(manifest)))
            continue
        for entry in seq.files:
            if not (entry.pinned or entry.crc_checked):
                why = f"its size or sha256 is not in the {manifest.dataset} manifest, so it cannot be verified"
                unpublished.append(FileOutcome(entry.path, FileStatus.UNPUBLISHED, why))
            else:
                tasks.append(FileTask(seq.name, entry, dest / entry.path))
    if need_urls and not manifest.mirrors:
        why = f"the {manifest.dataset} manifest lists no mirror URL; give a mirror (mirror=URL, --mirror URL)"
        unpublished += [FileOutcome(t.entry.path, FileStatus.UNPUBLISHED, why) for t in tasks if not t.entry.url]
        tasks = [t for t in tasks if t.entry.url]
    return Plan(manifest, list(manifest.mirrors), tasks, unpublished)


def urls_of(task: FileTask, base_urls: list[str]) -> list[str]:
    """Where a file is fetched from, in order: its own URL, then each mirror's ``BASE/PATH``."""
    own = [task.entry.url] if task.entry.url else []
    return own + [f"{base}/{quote(task.entry.path)}" for base in base_urls]


def _not_listed(manifest: Manifest) -> str:
    """Why a sequence whose manifest lists no files cannot be fetched, and what to do instead.

    A shipped manifest may list sequences whose files are not recorded (MarsLGPR's are not
    published yet): the data may exist, only not here (docs/download.md).
    """
    homepage = manifest.info.get("homepage")
    where = f"; the dataset's home page: {homepage}" if isinstance(homepage, str) and homepage else ""
    return (
        f"its files are not listed in the {manifest.dataset} manifest (no mirror URLs, sizes "
        "or sha256), so they cannot be fetched from here; give a mirror that has them (mirror=URL, --mirror URL) or a "
        f"manifest file that lists them (dataset=FILE, --dataset FILE), see docs/download.md{where}"
    )


def named_manifest(dataset: str | Path) -> Manifest:
    """A shipped dataset's manifest or a manifest file; a name that is neither is a bad argument."""
    path = Path(dataset)
    shipped = manifests_dir() / f"{dataset}.json"
    if not path.exists() and (path.suffix or not shipped.is_file()):
        names = sorted(p.stem for p in manifests_dir().glob("*.json"))
        raise ParameterError(
            "dataset", f"must be a shipped dataset ({', '.join(names)}) or a manifest file, not {str(dataset)!r}"
        )
    return load_manifest(dataset)


def check_space(dest: Path, tasks: list[FileTask]) -> int:
    """The bytes still to fetch for ``tasks`` (an archive's twice: it unpacks too); ``OutputError``
    if ``dest`` has not that much free."""
    needed = _needed_bytes(tasks)
    free = shutil.disk_usage(dest).free
    if needed > free:  # the system's shortage, not a wrong argument: exit 1
        raise OutputError(
            f"{dest}: {needed / 1e9:.2f} GB still to fetch but {free / 1e9:.2f} GB free; "
            "free space or pick another destination"
        )
    return needed


def _needed_bytes(tasks: list[FileTask]) -> int:
    needed = 0
    for task in tasks:
        part = part_path(task.target)
        have = part.stat().st_size if part.is_file() else 0
        size = task.entry.size_at_most
        needed += max(0, size - have) * (2 if task.entry.kind == "archive" else 1)  # archives unpack too
    return needed
