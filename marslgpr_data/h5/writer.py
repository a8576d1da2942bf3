"""Write one sequence file safely: the one path by which the converter and ``upgrade`` put a file in place."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .. import interrupt
from ..atomic import fsync_directory, partial_path, write_file
from ..errors import OutputError
from .attributes import Provenance
from .schema import sequence_image
from .validate import sidecar, validate_file, write_checksum

DESTINATION_LOCK = ".marslgpr-convert.lock"
"""The lock a directory of sequence files is held by while anything writes them (convert, upgrade)."""


def write_sequence_file(name: str, output: Path, arrays: Mapping[str, np.ndarray], made: Provenance) -> None:
    """Write, read back and check, rename into place, give the ``.sha256``; or leave nothing.

    The old ``.sha256`` goes first and the new one comes last: wherever a kill lands, a file
    and a ``.sha256`` beside it always belong together, and a file without one reads as an
    unfinished conversion (``validate`` says so, ``convert`` does it again). A Ctrl-C waits for
    those last steps; a ``.sha256`` that cannot be written leaves the checked file without one.
    """
    tmp = partial_path(output)
    renamed = False
    try:
        image = sequence_image(arrays, made)
        digest = hashlib.sha256(image).hexdigest()
        output.parent.mkdir(parents=True, exist_ok=True)
        write_file(tmp, image)
        del image
        problems = validate_file(tmp, check_sources=False, with_sidecar=False)
        if problems:
            raise OutputError(
                f"{name}: the written file {output} failed its own check ({problems[0]}); nothing was kept. "
                "If the destination disk is sound, please report this with the source log"
            )
        with interrupt.deferred():  # a Ctrl-C never leaves the new file without its .sha256
            sidecar(output).unlink(missing_ok=True)
            os.replace(tmp, output)
            renamed = True
            write_checksum(output, digest)
            fsync_directory(output.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if renamed:
            # The file is in place and was verified; only its .sha256 is missing. It is kept: an
            # upgraded file may be the only copy. Without a .sha256 it reads as unfinished, so
            # `convert` does it again and `upgrade` checks every dataset before taking it.
            raise OutputError(
                f"{name}: {output} is written and checked, but its .sha256 could not be ({exc.strerror or exc}); "
                "free space on the destination (or fix its permissions) and run again"
            ) from exc
        raise OutputError(
            f"{name}: cannot write {output} ({exc.strerror or exc}); "
            "free space on the destination (or fix its permissions) and run again"
        ) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
