"""Zip archives (FMUs, SSP files) checked before anything is read from them or extracted.

fmpy's ``extract`` refuses absolute paths and drive letters but passes ``..`` entries to
``zipfile.extractall``, which silently rewrites them (``../../x`` lands as ``x`` inside the
folder; fmpy 0.3.32, Python 3.11, measured): nothing is written outside, but an archive with such
entries is malformed and its author should hear it. The master refuses every entry whose path is
absolute, has a drive or device letter, a backslash or a ``..`` part, and extracts member by
member into the folder it chose (:func:`safe_extract`), checking each target stays inside it.
"""
from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath

from .errors import ConfigurationError


def open_archive(path: Path, field: str, what: str) -> zipfile.ZipFile:
    """``path`` as a ``ZipFile`` whose every entry is safe to extract; ``what`` names the kind of
    file ('an FMU', 'an SSP file') in the message."""
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile as e:
        raise ConfigurationError(field, str(path), f"{what} is a zip archive; this file is not one or is truncated "
                                                   f"({e})") from None
    except OSError as e:
        raise ConfigurationError(field, str(path), f"cannot be read: {e.strerror or e}") from None
    except Exception as e:  # a damaged header: zipfile raises NotImplementedError, ValueError, ... (found by fuzzing)
        raise ConfigurationError(field, str(path), f"damaged zip archive ({type(e).__name__}: {e}); copy or rebuild "
                                                   "it") from None
    for name in zf.namelist():
        problem = unsafe_entry(name)
        if problem:
            zf.close()
            raise ConfigurationError(field, str(path), f"archive entry {name!r} {problem}; every entry must be a "
                                                       "relative path inside the archive (rebuild it)")
    return zf


#: XML documents read from an archive (SystemStructure.ssd, .ssv, .ssm, modelDescription.xml) are
#: at most this many bytes uncompressed: a larger one (a zip bomb) is refused before it is read
MAX_XML_BYTES = 64 << 20


def check_xml_sizes(zf: zipfile.ZipFile, field: str, path) -> None:
    """Refuse an archive whose XML documents would decompress beyond :data:`MAX_XML_BYTES`."""
    for info in zf.infolist():
        name = info.filename
        if (name.endswith((".ssd", ".ssv", ".ssm")) or name == "modelDescription.xml") and info.file_size > MAX_XML_BYTES:
            raise ConfigurationError(field, str(path), f"archive entry {name!r} is {info.file_size} bytes "
                                                       f"uncompressed; at most {MAX_XML_BYTES} are read")


def unsafe_entry(name: str) -> str | None:
    """Why ``name`` (a zip entry or an archive-relative reference) is unsafe, or None."""
    if "\\" in name:
        return "contains a backslash"
    if name.startswith("/"):
        return "is an absolute path"
    parts = PurePosixPath(name).parts
    if parts and ":" in parts[0]:
        return "has a drive or device letter"
    if ".." in parts:
        return "has a '..' part (points outside the archive)"
    return None


def safe_extract(zf: zipfile.ZipFile, dest: Path) -> Path:
    """Extract the (already checked) archive into ``dest``, every target verified to be inside."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    root = dest.resolve()
    for info in zf.infolist():
        target = (root / info.filename).resolve()
        if target != root and root not in target.parents:  # pragma: no cover - unsafe_entry refused it
            raise ConfigurationError("archive", info.filename, f"would be written outside {root}")
        try:
            zf.extract(info, root)
        except OSError as e:  # a full disk, a file-size limit: name the file (not a bad archive)
            from .result import OutputError
            raise OutputError(target, e) from None
    return dest
