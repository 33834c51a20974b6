"""Which files beside an output belong to which run, and what a command may do with them.

A run of ``OUT`` writes ``OUT`` (or, with ``--overwrite``, ``.OUT.partial`` until it
is complete), checkpoints to ``OUT.ckpt`` and holds ``OUT.lock``
(:mod:`fibernet.guard`). Before a run or a resume touches anything, the functions
here decide from what lies there: resume a checkpoint that is this output's own
(:func:`resume_state`, :func:`check_belongs`), refuse an output that holds a result
(:func:`check_new_run`), replace the empty file of a failed start
(:func:`is_empty_start`), refuse names the directory cannot hold
(:func:`check_names`). The promises they keep: ``docs/reliability.md``.
"""

from __future__ import annotations

import os
import stat

from . import checkpoint as ckpt
from . import guard
from .output import OutputError, is_complete, read
from .schema import RESULT_NEUTRAL_KEYS


def partial_path(out_path) -> str:
    """Where ``--overwrite`` writes a new run of ``out_path`` until it is complete."""
    d, name = os.path.split(os.path.abspath(os.fspath(out_path)))
    return os.path.join(d, f".{name}.partial")


def resume_state(out_path, config=None):
    """What resuming ``out_path`` would do: ``(state, found)`` with state

    * ``"checkpoint"``: continue from ``found``, a :class:`checkpoint.Checkpoint`
      that belongs to ``out_path`` (see :func:`check_belongs`);
    * ``"complete"``: the file is finished, nothing to do (``found``: its data),
      whatever checkpoint lies beside it;
    * ``"restart"``: an unfinished file with no checkpoint (killed while building
      its network or before its first checkpoint): start it again (``found``: its data);
    * ``"missing"``: neither file nor checkpoint.

    ``fibernet resume`` and ``fibernet run --resume`` (and sweeps) all come here. With
    ``config``, one that differs from the stored config in anything that changes
    results raises :class:`checkpoint.ResumeError`, as do a damaged checkpoint or file
    and a checkpoint of another run.
    """
    out = os.fspath(out_path)
    cpath = ckpt.path_for(out)
    try:
        found = ckpt.peek(cpath)
    except ckpt.NotACheckpoint:
        # the user's file: no run of this output to resume, and none may replace it
        raise ckpt.ForeignCheckpoint(_foreign_text(out)) from None
    except ckpt.CheckpointError as e:
        raise ckpt.ResumeError(str(e)) from None
    data = None
    if os.path.lexists(out):
        try:
            data = read(out)
        except OutputError as e:
            if found is None:
                raise ckpt.ResumeError(str(e)) from None
            # the checkpoint holds everything the file should: it is rebuilt from it
    if found is not None and data is not None and data["complete"] and overwriting(found, out):
        data = None  # X is the old result that `--overwrite` keeps until the new one ends
    if data is not None and data["complete"]:
        same_config(data["config_toml"], config, out, out, data["attrs"])
        if found is not None and data["attrs"].get("run_id") == found.meta["run_id"]:
            try:
                os.remove(cpath)  # this run's own, left over from the moment it finished
            except OSError:
                pass
        return "complete", data
    if found is not None:
        check_belongs(found, out, data)
        # the lengths the network was built from: in the checkpoint's build record (the
        # file's /fibernet attributes get them only when it is finished)
        built = found.meta.get("sim", {}).get("build_info") or {}
        same_config(found.config_toml, config, out, cpath, {"lengths": built.get("lengths")})
        return "checkpoint", found
    if data is None:
        return "missing", None
    same_config(data["config_toml"], config, out, out, data["attrs"])
    return "restart", data


def overwriting(found, out: str) -> bool:
    """``found`` is the checkpoint of a ``--overwrite`` run of ``out`` whose partial file,
    written by that run (same run id), is there."""
    part = partial_path(out)
    if found.meta.get("data_file") != os.path.basename(part) or not os.path.exists(part):
        return False
    try:
        return read(part)["attrs"].get("run_id") == found.meta["run_id"]
    except OutputError:
        return True  # damaged by a kill mid-write: the checkpoint rebuilds it


def check_belongs(found, out: str, data: dict | None) -> None:
    """Refuse (:class:`checkpoint.ResumeError`) a checkpoint that is not ``out``'s own.

    A checkpoint names the output it was written for and the file it writes into
    (``out`` itself, or ``.OUT.partial`` for an ``--overwrite`` run); that file, where
    it can be read, carries the checkpoint's run id and config. A checkpoint renamed
    or copied beside another file therefore never writes into, renames or deletes a
    file of another run.
    """
    meta, cpath, name = found.meta, found.path, os.path.basename(out)
    own = meta.get("output", meta["data_file"])
    allowed = (name, os.path.basename(partial_path(out)))
    if own != name or meta["data_file"] not in allowed:
        raise ckpt.ForeignCheckpoint(
            f"{cpath} is the checkpoint of {own}, not of {name} (renamed or "
            f"copied?); move it back beside {own} or remove it"
        )
    target = os.path.join(os.path.dirname(os.path.abspath(out)), meta["data_file"])
    if target != os.path.abspath(out):
        try:
            data = read(target) if os.path.lexists(target) else None
        except OutputError:
            data = None  # damaged by a kill mid-write: the checkpoint rebuilds it
    if data is None:
        return
    if data["attrs"].get("run_id") != meta["run_id"] or data["config_toml"] != found.config_toml:
        raise ckpt.ForeignCheckpoint(
            f"{cpath} belongs to another run than {target} (run id "
            f"{meta['run_id'][:8]}, the file's "
            f"{str(data['attrs'].get('run_id', 'none'))[:8]}); remove the "
            f"checkpoint or choose another output"
        )


def same_config(stored_toml: str, config, out: str, source: str, attrs=None) -> None:
    """ResumeError unless ``config`` (None: nothing to compare) is the stored one up to
    the keys that do not change results, and, where the output's ``attrs`` are at hand,
    its length file still holds the lengths the run was built from."""
    if config is None:
        return
    from .build import lengths_changed

    stored = ckpt.stored_config(stored_toml, source)
    changes = ckpt.config_changes(stored, config)
    if not changes and attrs is not None:
        changes = [why] if (why := lengths_changed(config, attrs)) else []
    if changes:
        shown = "; ".join(changes[:5]) + ("; ..." if len(changes) > 5 else "")
        raise ckpt.ResumeError(
            f"cannot resume {out}: the config differs from the one in {source} "
            f"({shown}); only {', '.join(RESULT_NEUTRAL_KEYS)} may change"
        )


def is_empty_start(out: str, *, owned: bool = False) -> bool:
    """``out`` is what a run killed before its first checkpoint leaves: a readable,
    unfinished fibernet file with no sample, no checkpoint and no live owner (``owned``:
    the caller holds its lock). Such a file holds nothing to keep, and a rerun replaces
    it without ``--overwrite``."""
    if os.path.lexists(ckpt.path_for(out)) or (not owned and guard.owner_of(out)):
        return False
    try:
        data = read(out)
    except OutputError:
        return False
    steps = [len(el["step"]) for el in data["observables"].values()]
    return not data["complete"] and not any(steps) and not data["snapshots"]


def check_new_run(out: str) -> str | None:
    """What a run of ``out`` that neither resumes nor overwrites finds there.

    Refuses, before anything is built, an ``out`` another live process is writing
    (:class:`guard.LockedError`), an ``out`` beside a checkpoint of an unfinished run
    (:class:`checkpoint.CheckpointError`) and an ``out`` that holds anything to
    keep (:class:`OutputError`), each in one line naming the option that does what the
    user may have meant. Returns a note to show when ``out`` is an empty start
    (:func:`is_empty_start`), which the run replaces; None when there is no ``out``.
    """
    owner = guard.owner_of(out)
    if owner:
        # said first: the checkpoint beside it is that live run's, and --resume would
        # only be refused for the same reason
        raise guard.busy(out, owner)
    cpath = ckpt.path_for(out)
    foreign = foreign_checkpoint(out)
    if foreign:
        raise OutputError(foreign)
    if os.path.lexists(cpath) and not is_complete(out):
        raise ckpt.CheckpointError(
            f"{cpath} holds a checkpoint of an unfinished run of {out}; "
            f"use --resume to continue it or --overwrite to start over"
        )
    if not os.path.lexists(out):
        return None
    if not is_empty_start(out):
        raise OutputError(
            f"output file {out} exists; use --overwrite to replace it or -o to choose another"
        )
    return (
        f"{out} holds no sample of an earlier run that stopped before its first checkpoint; "
        f"replacing it"
    )


def remove_stale(out: str) -> list[str]:
    """Remove what a writer of ``out`` killed while making the file left beside it
    (``layout.creating_files``: files fibernet made exclusively under a name of its
    own, never renamed to ``out``); the caller holds ``out``'s lock, so no live
    writer is making one. Returns the paths removed."""
    from .output.layout import creating_files

    gone = []
    for path in creating_files(out):
        try:
            os.remove(path)
            gone.append(path)
        except OSError:
            pass
    return gone


def not_replaceable(path: str) -> str | None:
    """Why fibernet must not replace what is at ``path`` (a device, a FIFO, a socket:
    ``--overwrite`` as root replaced /dev/null's node with a file), or None. A symbolic
    link is replaced by the new file, its target left as it is."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return None
    for test, kind in (
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return f"{path} is {kind}, not a regular file: fibernet writes only regular files"
    return None


def foreign_checkpoint(out: str) -> str | None:
    """Why ``out``'s checkpoint name holds a file fibernet must not replace (one that is
    not a fibernet checkpoint, nor a damaged one), or None."""
    cpath = ckpt.path_for(out)
    if not os.path.lexists(cpath) or not ckpt.is_foreign(cpath):
        return None
    return _foreign_text(out)


def _foreign_text(out: str) -> str:
    return (
        f"{ckpt.path_for(out)} is not a fibernet checkpoint, and a run of {out} writes its "
        f"checkpoint there; move it or choose another output name"
    )


def check_names(out: str) -> None:
    """Every file a run writes beside ``out`` must be creatable: refuse up front a missing
    or read-only directory, and a name
    whose checkpoint's private name (``.OUT.ckpt.XXXXXXXX.tmp``) would be too long, instead of failing at the
    first checkpoint with a file already written; and a name taken by what fibernet
    must not replace (:func:`not_replaceable`, :func:`foreign_checkpoint`)."""
    d = os.path.dirname(os.path.abspath(out)) or "."
    if not os.path.isdir(d):
        raise OutputError(f"{out}: directory {d} does not exist")
    if not os.access(d, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: directory {d} is not writable")
    try:
        limit = os.pathconf(d, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):  # no pathconf on Windows
        limit = 255
    longest = max(
        len(os.fsencode(os.path.basename(p)))
        for p in (
            ckpt.tmp_name_example(ckpt.path_for(out)),
            partial_path(out),
            guard.lock_path(out),
            # the name the writer makes the file under (output.layout.creating_files)
            os.path.join(os.path.dirname(out), "." + os.path.basename(out) + ".XXXXXXXX.creating"),
        )
    )
    for path in (out, ckpt.path_for(out), guard.lock_path(out)):
        why = not_replaceable(path)
        if why:
            raise OutputError(why)
    why = foreign_checkpoint(out)
    if why:  # a name problem, not a failed save: no "previous checkpoint kept"
        raise OutputError(why)
    if longest > limit:
        raise OutputError(
            f"{out}: file name too long for the files written beside it (the longest: "
            f"{os.path.basename(out)}.ckpt's, .{os.path.basename(out)}.ckpt.XXXXXXXX.tmp; "
            f"at most {limit} bytes in this directory; shorten the name "
            f"by {longest - limit})"
        )
