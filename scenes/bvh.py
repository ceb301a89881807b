"""BVH motion capture (``HIERARCHY`` ... ``MOTION``, any channel order, CMU "cgspeed", Biovision-style
or a user joint map) read into a :class:`scenes.source_take.SourceTake` and retargeted
(:mod:`scenes.retarget`).

Checked before anything is computed, every error one line naming the file, the line and the field:
at most :data:`MAX_JOINTS` joints (End Sites included), each ``CHANNELS`` count 0..6 with known
channel names, ``OFFSET`` three numbers, one ``ROOT``, unique joint names; ``Frames:`` 1 to
:data:`~scenes.motion.MAX_FRAMES` (and frames x joints within
:data:`~scenes.source_take.MAX_JOINT_FRAMES`), ``Frame Time:`` within
:data:`~scenes.source_take.FRAME_TIME_S`; then *every* frame line holds exactly as many numbers as
the hierarchy has channels (a line with one missing no longer shifts every later channel), all
finite and within :data:`~scenes.source_take.MAX_ABS_VALUE`. Complete frame lines after the declared
frames are checked the same way and then ignored (``meta["ignored_frame_lines"]``: some exporters
write one more).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from scenes.motion import MAX_FRAMES, Motion
from scenes.retarget import Drive, ResolvedMap, resolve_joint_map, take_to_motion
from scenes.rotations import matrix_to_quat
from scenes.skeleton import axis_angle_matrices
from scenes.source_take import (FRAME_TIME_S, MAX_ABS_VALUE, SourceTake, check_frame_count,
                                read_source_text)

MAX_JOINTS = 1000  # joints of a BVH hierarchy, End Sites included
_CHANNEL_NAMES = {f"{a}{k}" for a in "xyz" for k in ("position", "rotation")}


@dataclass
class BvhFile:
    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3) file units and axes
    channels: list[list[str]]  # per joint, e.g. ["Xposition", ..., "Zrotation", ...]; end sites: []
    frames: np.ndarray  # (T, total channels)
    frame_time: float
    ignored_frame_lines: int = 0  # complete frame lines after the declared 'Frames:' count


def _number(tok: str) -> float | None:
    """The number ``tok`` spells when it is finite and within :data:`MAX_ABS_VALUE`, else None."""
    try:
        v = float(tok)
    except ValueError:
        return None
    return v if abs(v) <= MAX_ABS_VALUE else None


def parse_bvh(text: str, where: str = "bvh") -> BvhFile:
    """Parse BVH text: any channel order per joint; end sites become joints named ``<parent>_end``.
    ValueError ``"{where}: line N: ..."`` (one line) on anything malformed, see the module docstring."""
    lines = text.split("\n")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    pending: int | None = None
    roots = 0
    seen: dict[str, int] = {}

    def fail(ln: int, msg: str):
        raise ValueError(f"{where}: line {ln + 1}: {msg}")

    def tokens_from(ln0: int, k0: int):
        """(line index, token index, token) from line ``ln0``'s token ``k0`` on."""
        for ln in range(ln0, len(lines)):
            toks = lines[ln].split()
            for k in range(k0 if ln == ln0 else 0, len(toks)):
                yield ln, k, toks[k]

    first = next(tokens_from(0, 0), None)
    if first is None or first[2].upper() != "HIERARCHY":
        raise ValueError(f"{where}: expected 'HIERARCHY' at the start of a BVH file")
    it = tokens_from(first[0], first[1] + 1)

    def take(what: str, ln: int):
        nxt = next(it, None)
        if nxt is None:
            fail(ln, f"unexpected end of file reading {what}")
        return nxt

    motion_at = None
    for ln, k, t in it:
        tu = t.upper()
        if tu in ("ROOT", "JOINT", "END"):
            _, _, name = take("a joint name" if tu != "END" else "End Site", ln)
            if len(names) >= MAX_JOINTS:
                fail(ln, f"more than {MAX_JOINTS} joints (End Sites included)")
            parent = stack[-1] if stack else -1
            if tu == "END":
                if parent < 0:
                    fail(ln, "End Site outside a joint")
                name = f"{names[parent]}_end"
            elif tu == "ROOT":
                if stack:
                    fail(ln, f"ROOT {name!r} inside another joint")
                roots += 1
                if roots > 1:
                    fail(ln, f"a second ROOT {name!r}; expected exactly one ROOT joint")
            elif not stack:
                fail(ln, f"JOINT {name!r} outside the ROOT joint")
            if name in seen:
                fail(ln, f"joint name {name!r} also used at line {seen[name] + 1}; joint names must be unique")
            seen[name] = ln
            names.append(name)
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            pending = len(names) - 1
        elif t == "{":
            if pending is None:
                fail(ln, "'{' without a joint")
            stack.append(pending)
            pending = None
        elif t == "}":
            if not stack:
                fail(ln, "unbalanced '}'")
            stack.pop()
        elif tu == "OFFSET":
            if not stack:
                fail(ln, "OFFSET outside a joint")
            vals = [_number(take("OFFSET", ln)[2]) for _ in range(3)]
            if None in vals:
                fail(ln, f"OFFSET of joint {names[stack[-1]]!r} must be 3 finite numbers within "
                     f"+-{MAX_ABS_VALUE:g}")
            offsets[stack[-1]] = vals
        elif tu == "CHANNELS":
            if not stack:
                fail(ln, "CHANNELS outside a joint")
            tok = take("CHANNELS", ln)[2]
            if not tok.isdigit() or int(tok) > 6:
                fail(ln, f"CHANNELS count must be an integer 0..6, got {tok!r}")
            ch = [take("CHANNELS", ln)[2] for _ in range(int(tok))]
            for c in ch:
                if c.lower() not in _CHANNEL_NAMES:
                    fail(ln, f"unknown channel {c!r} (expected X/Y/Z position/rotation)")
            channels[stack[-1]] = ch
        elif tu == "MOTION":
            motion_at = (ln, k)
            break
        else:
            fail(ln, f"unexpected token {t[:40]!r} in HIERARCHY")
    if motion_at is None:
        raise ValueError(f"{where}: no MOTION section")
    if stack or not names:
        raise ValueError(f"{where}: HIERARCHY is incomplete (unbalanced braces or no joints)")
    nch = sum(len(c) for c in channels)
    if nch == 0:
        raise ValueError(f"{where}: the HIERARCHY declares no CHANNELS")
    # MOTION header: 'Frames: N' then 'Frame Time: seconds'; frame lines start on the next line
    it = tokens_from(motion_at[0], motion_at[1] + 1)
    head = [next(it, (len(lines) - 1, 0, "")) for _ in range(5)]
    words = [h[2].lower() for h in head]
    if words[0] != "frames:" or words[2:4] != ["frame", "time:"]:
        fail(head[0][0], "MOTION must start with 'Frames: N' and 'Frame Time: seconds'")
    if not words[1].isdigit() or not 1 <= int(words[1]) <= MAX_FRAMES:
        fail(head[1][0], f"'Frames:' must be an integer 1..{MAX_FRAMES}, got {head[1][2][:20]!r}")
    T = int(words[1])
    check_frame_count(T, len(names), f"{where}: line {head[1][0] + 1}", "'Frames:'")
    ln, k, tok = head[4]
    lo, hi = FRAME_TIME_S
    ft = _number(tok)
    if ft is None or not lo <= ft <= hi:
        fail(ln, f"'Frame Time:' must be {lo:g} to {hi:g} seconds, got {tok[:20]!r}")
    if k != len(lines[ln].split()) - 1:
        fail(ln, "frame data must start on the line after 'Frame Time:'")
    rows = [(i, r) for i, r in enumerate(lines[ln + 1:], start=ln + 1) if r.strip()]
    if len(rows) < T:
        raise ValueError(f"{where}: MOTION has {len(rows)} frame lines; expected Frames ({T}) x channels "
                         f"({nch}): {T} lines of {nch} numbers")
    for f, (i, r) in enumerate(rows):
        n = len(r.split())
        if n != nch:
            fail(i, f"frame {f} has {n} numbers; expected {nch}, one per channel of the HIERARCHY")
    try:
        vals = np.array(" ".join(r for _, r in rows).split(), dtype=np.float64).reshape(len(rows), nch)
    except ValueError:
        for f, (i, r) in enumerate(rows):
            for c, x in enumerate(r.split()):
                try:
                    float(x)
                except ValueError:
                    fail(i, f"frame {f} channel {c + 1} is {x[:20]!r}; expected a number")
        raise
    bad = ~(np.abs(vals) <= MAX_ABS_VALUE)
    if bad.any():
        f, c = np.argwhere(bad)[0]
        fail(rows[f][0], f"frame {f} channel {c + 1} is {vals[f, c]:g}; expected a finite number within "
             f"+-{MAX_ABS_VALUE:g}")
    return BvhFile(names, parents, np.array(offsets), channels, vals[:T], ft, len(rows) - T)


def bvh_local(bvh: BvhFile) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, J, 3, 3) and translations (T, J, 3) (offset + position channels), file
    axes and units. Rotation channels compose in their listed order: ``R = R_c1 R_c2 R_c3``."""
    T, J = len(bvh.frames), len(bvh.names)
    R = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    tr = np.broadcast_to(bvh.offsets, (T, J, 3)).copy()
    col = 0
    for j, ch in enumerate(bvh.channels):
        for c in ch:
            a = "xyz".index(c[0].lower())
            v = bvh.frames[:, col]
            if c.lower().endswith("position"):
                tr[:, j, a] += v
            else:
                e = np.zeros(3)
                e[a] = 1.0
                R[:, j] = R[:, j] @ axis_angle_matrices(e, np.deg2rad(v))
            col += 1
    return R, tr


def _cmu_hand_aim(s: str, S: str) -> tuple[str, ...]:
    """Where a CMU hand bone points, first present wins (thumbs, e.g. LThumb / LeftHandThumb1, are not
    used: they branch off the hand at an angle)."""
    return (f"{s.upper()}Fingers", f"{S}HandIndex1", f"{S}HandMiddle1", f"{S}Fingers", f"{S}FingerBase_end",
            f"{S}HandIndex1_end")


def _cmu_map() -> dict[str, Drive]:
    m = {"pelvis": Drive("Hips"), "torso": Drive("Spine1", ("Spine", "Neck")),
         "neck": Drive("Head", ("Neck", "Head"))}
    for s, S in (("l", "Left"), ("r", "Right")):
        m.update({
            f"{s}_clavicle": Drive(f"{S}Shoulder"),
            f"{s}_shoulder": Drive(f"{S}Arm", (f"{S}Arm", f"{S}ForeArm")),
            f"{s}_elbow": Drive(f"{S}ForeArm", (f"{S}ForeArm", f"{S}Hand")),
            # the hand's child differs between the cgspeed releases (LFingers in the first one,
            # LeftHandIndex1 in the later ones, both under a zero-length LeftFingerBase); with none of
            # them the hand's End Site or the forearm's direction is used (resolve_joint_map)
            f"{s}_wrist": Drive(f"{S}Hand", (f"{S}Hand", _cmu_hand_aim(s, S))),
            f"{s}_hip": Drive(f"{S}UpLeg", (f"{S}UpLeg", f"{S}Leg")),
            f"{s}_knee": Drive(f"{S}Leg", (f"{S}Leg", f"{S}Foot")),
            f"{s}_ankle": Drive(f"{S}Foot"),
        })
    return m


def _biovision_map() -> dict[str, Drive]:
    m = {"pelvis": Drive("Hips"), "torso": Drive("Chest", ("Ab", "Neck")), "neck": Drive("Head", ("Neck", "Head"))}
    for s, S in (("l", "Left"), ("r", "Right")):
        m.update({
            f"{s}_clavicle": Drive(f"{S}Collar"),
            f"{s}_shoulder": Drive(f"{S}Shoulder", (f"{S}Shoulder", f"{S}Elbow")),
            f"{s}_elbow": Drive(f"{S}Elbow", (f"{S}Elbow", f"{S}Wrist")),
            f"{s}_wrist": Drive(f"{S}Wrist", (f"{S}Wrist", f"{S}Wrist_end")),
            f"{s}_hip": Drive(f"{S}Hip", (f"{S}Hip", f"{S}Knee")),
            f"{s}_knee": Drive(f"{S}Knee", (f"{S}Knee", f"{S}Ankle")),
            f"{s}_ankle": Drive(f"{S}Ankle"),
        })
    return m


# name -> joint map; load_bvh picks the first that resolves on the file (resolve_joint_map: candidate
# names, first present wins; a missing aim end falls back). Extend with your own.
BVH_JOINT_MAPS: dict[str, dict[str, Drive]] = {"cmu": _cmu_map(), "biovision": _biovision_map()}
# file length unit -> mm; "cmu" = the CMU ASF length unit (1/0.45 inch) used by the cgspeed BVH set
BVH_UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4, "cmu": 25.4 / 0.45}


def _pick_map(names: list[str], joint_map, where: str, parents, rest) -> tuple[str, ResolvedMap]:
    """The joint map (its name and its resolution) for a skeleton; ValueError (one line) otherwise."""
    if isinstance(joint_map, dict):
        r = resolve_joint_map(joint_map, names, parents, rest)
        if r.missing:
            raise ValueError(f"{where}: joint map names joints the file lacks: {', '.join(r.missing)}")
        return "custom", r
    if joint_map is not None:
        if joint_map not in BVH_JOINT_MAPS:
            raise ValueError(f"{where}: unknown joint map {joint_map!r}; expected one of {', '.join(BVH_JOINT_MAPS)}")
        r = resolve_joint_map(BVH_JOINT_MAPS[joint_map], names, parents, rest)
        if r.missing:
            raise ValueError(f"{where}: joint map {joint_map!r} names joints the file lacks: {', '.join(r.missing)}")
        return joint_map, r
    lacks = []
    for k, m in BVH_JOINT_MAPS.items():
        r = resolve_joint_map(m, names, parents, rest)
        if not r.missing:
            return k, r
        lacks.append(f"{k} lacks {', '.join(r.missing)}")
    raise ValueError(f"{where}: no joint map fits this skeleton ({'; '.join(lacks)}; file joints: "
                     f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''}) "
                     f"-- pass joint_map={{project joint: Drive(...)}}")



def strip_namespaces(names: list[str]) -> tuple[list[str], str | None]:
    """Joint names without the namespace an exporter put before them ("mixamorig:Hips", "Character1:Hips"
    -> "Hips"): the text after the last ':' of each name, when that leaves the names distinct. Returns the
    names and the namespace removed (the first one, or None when nothing was removed)."""
    if not any(":" in n for n in names):
        return list(names), None
    short = [n.rsplit(":", 1)[-1] for n in names]
    if len(set(short)) != len(short) or not all(short):
        return list(names), None
    return short, next(n.rsplit(":", 1)[0] for n in names if ":" in n)


def is_reference_line(bvh: BvhFile) -> bool:
    """True when the first motion line is a reference pose written before the take, as in the CMU
    cgspeed conversions: its position channels equal the next line's, and its rotations are few
    whole degrees (a T-pose with a handful of fixed values) while the next line's are not."""
    if len(bvh.frames) < 3:
        return False
    is_pos = np.array([c.lower().endswith("position") for ch in bvh.channels for c in ch])
    first, second = bvh.frames[0], bvh.frames[1]
    rot0, rot1 = first[~is_pos], second[~is_pos]
    return bool(np.array_equal(first[is_pos], second[is_pos]) and np.all(rot0 == np.round(rot0))
                and np.count_nonzero(rot0) <= max(3, rot0.size // 8) and np.any(rot1 != np.round(rot1)))


def read_bvh(path, joint_map=None, units: str = "auto", up: str = "y", reference_line: str = "auto"
             ) -> tuple[SourceTake, dict[str, Drive]]:
    """Parse a BVH file into a :class:`SourceTake` in the project's axes and mm, and its joint map
    resolved for this file (one joint name per field; see :func:`resolve_joint_map`; synthetic aim
    points it needs are added to the take as channel-less joints, and ``meta["aim_fallbacks"]`` says
    which project joints use one).

    ``up``: the file's up axis (BVH convention: y). The file's left axis is taken from its hips
    (left hip minus right hip, snapped to an axis); forward = left x up. ``units``: one of
    :data:`BVH_UNITS` or ``"auto"`` (the unit that makes thigh + shank closest to 850 mm).
    ``reference_line``: "auto" drops a first motion line that is a reference pose, not part of the
    take (:func:`is_reference_line`; ``meta["reference_line_dropped"]``), "keep" keeps every line.
    Joint names in a namespace ("mixamorig:LeftArm") are matched without it (:func:`strip_namespaces`;
    ``meta["namespace_stripped"]``), unless ``joint_map`` is a dict (which names the file's joints).
    """
    path = Path(path)
    if reference_line not in ("auto", "keep"):
        raise ValueError(f"{path}: reference_line must be 'auto' or 'keep', got {reference_line!r}")
    bvh = parse_bvh(read_source_text(path, "BVH"), where=str(path))
    dropped = reference_line == "auto" and is_reference_line(bvh)
    if dropped:
        bvh = replace(bvh, frames=bvh.frames[1:])
    names, namespace = strip_namespaces(bvh.names)  # Mixamo, MotionBuilder: "mixamorig:Hips"
    if namespace is not None and not isinstance(joint_map, dict):  # a map of the user's names their own
        bvh = replace(bvh, names=names)
    else:
        namespace = None
    rest = np.zeros((len(bvh.names), 3))
    for j, p in enumerate(bvh.parents):
        rest[j] = bvh.offsets[j] + (rest[p] if p >= 0 else 0.0)
    mname, res = _pick_map(bvh.names, joint_map, str(path), bvh.parents, rest)
    jmap = res.drives
    if res.extra:  # synthetic aim points: channel-less children, like End Sites
        names, parents, offs, chans = list(bvh.names), list(bvh.parents), [bvh.offsets], list(bvh.channels)
        for n, (par, off) in res.extra.items():
            names.append(n)
            parents.append(names.index(par))
            offs.append(np.asarray(off)[None])
            chans.append([])
        bvh = BvhFile(names, parents, np.concatenate(offs), chans, bvh.frames, bvh.frame_time,
                      bvh.ignored_frame_lines)
        rest = np.vstack([rest] + [rest[bvh.names.index(par)] + off for par, off in res.extra.values()])
    Rf, trf = bvh_local(bvh)
    if up not in ("x", "y", "z"):
        raise ValueError(f"{path}: up must be 'x', 'y' or 'z', got {up!r}")
    u = np.zeros(3)
    u["xyz".index(up)] = 1.0
    lh, rh = jmap["l_hip"].aim[0], jmap["r_hip"].aim[0]
    lv = rest[bvh.names.index(lh)] - rest[bvh.names.index(rh)]
    lv = lv - u * (lv @ u)
    k = int(np.argmax(np.abs(lv)))
    left = np.zeros(3)
    left[k] = np.sign(lv[k])
    if not np.any(lv) or k == "xyz".index(up):
        raise ValueError(f"{path}: cannot tell left from right: the hips {lh!r}, {rh!r} coincide")
    C = np.stack([np.cross(left, u), left, u])  # rows: forward, left, up
    leg = 0.0
    for s in "lr":
        for a, b in (jmap[f"{s}_hip"].aim, jmap[f"{s}_knee"].aim):
            leg += 0.5 * np.linalg.norm(rest[bvh.names.index(b)] - rest[bvh.names.index(a)])
    if units == "auto":
        if leg <= 0:
            raise ValueError(f"{path}: zero leg length; pass units= one of {', '.join(BVH_UNITS)}")
        units = min(BVH_UNITS, key=lambda k_: abs(np.log(leg * BVH_UNITS[k_] / 850.0)))
    if units not in BVH_UNITS:
        raise ValueError(f"{path}: units must be 'auto' or one of {', '.join(BVH_UNITS)}, got {units!r}")
    mm = BVH_UNITS[units]
    root = bvh.parents.index(-1)
    offsets = (bvh.offsets * mm) @ C.T
    offsets[root] = 0.0
    Lp = C @ Rf @ C.T
    T = len(bvh.frames)
    take = SourceTake(path.name, tuple(bvh.names), tuple(bvh.parents), offsets, matrix_to_quat(Lp),
                      (trf[:, root] * mm) @ C.T, np.arange(T) * bvh.frame_time,
                      {"format": "bvh", "joint_map": mname, "units": units, "up": up, "loop": "none",
                       "axes_to_project": C.tolist(), **({"aim_fallbacks": res.fallbacks} if res.fallbacks else {}),
                       **({"ignored_frame_lines": bvh.ignored_frame_lines} if bvh.ignored_frame_lines else {}),
                       **({"reference_line_dropped": True} if dropped else {}),
                       **({"namespace_stripped": namespace} if namespace is not None else {})})
    return take, jmap


def load_bvh(path, fps: float | None = None, subject="S1", joint_map=None, units: str = "auto",
             up: str = "y", floor: str | None = "auto", reference_line: str = "auto") -> Motion:
    """A BVH take as a Motion for ``subject``. ``joint_map``: a name in :data:`BVH_JOINT_MAPS`, a dict
    ``{project joint: Drive}``, or None to pick the first map whose joints the file has (candidate
    names resolved per file; ``meta["dof_sources"]`` names the joints actually used).
    ``reference_line``: see :func:`read_bvh` (a leading reference pose is dropped by default)."""
    take, jmap = read_bvh(path, joint_map, units, up, reference_line)
    return take_to_motion(take, jmap, fps, subject, floor, _attribution(take))


def _attribution(take: SourceTake) -> str:
    if take.meta.get("joint_map") == "cmu":
        from scenes.assets import attributions

        return attributions()["cmu-bvh"]["attribution"] + f" (take {take.name})"
    return f"motion capture file {take.name} (user-supplied; see its own licence)"

