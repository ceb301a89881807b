"""`gidrmbo inject KIND DATASET --out DATASET2`: stress injectors (tools.inject), one sub-command per kind.

    gidrmbo inject blackout    data/walk --out data/walk-dark --frames 20:35 [--cameras C1,C2]
    gidrmbo inject occluder    data/walk --out data/walk-occ --shape pillar --position 1500,200
    gidrmbo inject occluder    data/walk --out data/walk-occ --shape blob --camera C1 --cover 0.25 --follow
    gidrmbo inject ambiguity   data/walk --out data/walk-amb --min-iou 0.8
    gidrmbo inject noise       data/walk --out data/walk-noisy --noise holes --strength 0.2 --seed 3
    gidrmbo inject calibration data/walk --out data/walk-cal --rotation 1 --translation 20 --seed 3
"""
from __future__ import annotations


def _numbers(text, option: str, count: tuple, what: str) -> tuple | None:
    """'1,2' -> (1.0, 2.0) with len in ``count``, else ValueError naming ``option``."""
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        vals = ()
    if len(vals) not in count:
        raise ValueError(f"{option}: expected {what}, got {text!r}")
    return vals


def _summary(kind: str, rec: dict) -> str:
    if kind == "blackout":
        return f"blackout of frames {rec['frames'][0]}:{rec['frames'][1]} in {', '.join(rec['cameras'])}"
    if kind == "noise":
        return f"{rec['noise']} noise at strength {rec['strength']:g} ({rec['meaning']}), {rec['changed_fraction']:.4f} of the pixels changed"
    if kind == "calibration":
        return (f"cameras {', '.join(rec['cameras'])} turned by {rec['rotation_deg']:g} deg and moved by "
                f"{rec['translation_mm']:g} mm")
    if kind == "ambiguity":
        return (f"{len(rec['chosen_frames'])} ambiguous frames (mirror IoU >= {rec['min_iou']:g} in at least "
                f"{rec['min_views']} view(s)) in {rec['frames'][0]}:{rec['frames'][1]}")
    fr = ", ".join(f"{k} {v:.3f}" for k, v in rec["mean_occluded_fraction"].items())
    return f"{len(rec['occluders'])} {rec['occluders'][0]['shape']} occluder(s); mean occluded fraction {fr}"


def run(args) -> int:
    from tools.dataset import open_dataset
    from tools.inject import inject

    kind = args.kind
    opts = {"seed": args.seed}
    if kind != "calibration":
        opts["frames"] = args.frames
    if kind in ("blackout", "noise", "calibration"):
        opts["cameras"] = args.cameras
    if kind == "noise":
        opts.update(which=args.noise, strength=args.strength, azimuth_deg=args.azimuth)
    elif kind == "calibration":
        opts.update(rotation_deg=args.rotation, translation_mm=args.translation)
    elif kind == "ambiguity":
        opts.update(min_iou=args.min_iou, min_views=args.min_views)
    elif kind == "occluder":
        place = args.place or ("position" if args.position is not None else "auto")
        opts.update(shape=args.shape, place=place, yaw_deg=args.yaw, cover=args.cover, distance=args.distance,
                    follow=args.follow, camera=args.camera,
                    size=_numbers(args.size, "--size", (2, 3), "sizes in mm separated by commas"),
                    position=_numbers(args.position, "--position", (2,), "X,Y on the floor in mm"),
                    velocity=_numbers(args.velocity, "--velocity", (2,), "VX,VY in mm/s") or (0.0, 0.0))
        if place == "auto" and args.camera is None:
            raise ValueError("--camera: automatic placement needs the camera(s) to occlude, e.g. --camera C1")
        if place == "position" and args.position is None:
            raise ValueError("--position: --place position needs X,Y on the floor in mm")
    out = inject(kind, args.dataset, args.out, overwrite=args.overwrite, **opts)
    if not args.quiet:
        rec = open_dataset(out).metadata["injections"][-1]
        print(f"wrote {out}: {_summary(kind, rec)} (seed {rec['seed']})")
    return 0


def register(sub) -> None:
    from tools.inject import NOISE_KINDS, NOISE_STRENGTH, OCCLUDER_SHAPES, OCCLUDER_SIZES

    p = sub.add_parser("inject", help="stress injectors: blackout, occluder, ambiguity, noise, calibration",
                       description="Write a new dataset from DATASET with an injected stress (the input is never "
                                   "modified): which views are observed, the pixels that changed, and a record of "
                                   "the injection (options, seed, per-frame facts) go with it. Injectors compose: "
                                   "inject into an injected dataset.")
    ksub = p.add_subparsers(dest="kind", metavar="KIND", required=True)

    def common(k):
        k.add_argument("dataset", help="input dataset directory (gidrmbo generate or inject)")
        k.add_argument("--out", required=True, help="dataset directory to write")
        k.add_argument("--seed", type=int, default=0, help="seed of the injection's randomness (default 0)")
        k.add_argument("--overwrite", action="store_true", help="replace an existing --out dataset")
        k.add_argument("--quiet", action="store_true")
        k.set_defaults(func=run)

    def frames(k):
        k.add_argument("--frames", help="START:STOP frames to inject into (default: all)")

    def cameras(k):
        k.add_argument("--cameras", default="all", help="comma-separated camera names or indices (default all)")

    k = ksub.add_parser("blackout", help="cameras blocked for a range of frames: no silhouette there",
                        description="Cameras see nothing in --frames: empty silhouettes, marked as not observed "
                                    "(the trackers leave those views out of the objective).")
    common(k), frames(k), cameras(k)

    k = ksub.add_parser("occluder", help="3-D occluders cut the silhouettes where they stand in front of the body",
                        description="A pillar, a box or a person-sized blob, rendered with depth against the body: "
                                    "each camera's silhouette is cut where the occluder is nearer than the body. "
                                    "Placed at --position (moving at --velocity), or automatically (--camera) between "
                                    "a camera and the body, sideways to cover --cover of the body in that camera. "
                                    "The occluded fraction is recorded per camera and frame.")
    common(k), frames(k)
    k.add_argument("--shape", default="pillar", choices=OCCLUDER_SHAPES, help="occluder shape (default pillar)")
    k.add_argument("--size", help="mm: pillar RADIUS,HEIGHT; box X,Y,Z; blob semi-axes X,Y,Z (defaults " +
                   "; ".join(f"{s} {','.join(f'{v:g}' for v in v_)}" for s, v_ in OCCLUDER_SIZES.items()) + ")")
    k.add_argument("--place", choices=["position", "auto"],
                   help="position (at --position) or auto (between --camera and the body); default: position "
                        "when --position is given, else auto")
    k.add_argument("--position", help="X,Y floor position in mm (frame 0)")
    k.add_argument("--velocity", help="VX,VY in mm/s (default 0,0: standing still)")
    k.add_argument("--yaw", type=float, default=0.0, help="box turn about the vertical in degrees (--place position)")
    k.add_argument("--camera", help="auto: comma-separated cameras, one occluder in front of each")
    k.add_argument("--cover", type=float, default=0.25, help="auto: fraction of the body to cover (default 0.25)")
    k.add_argument("--distance", type=float, default=0.5,
                   help="auto: where between the camera (0) and the body (1) it stands (default 0.5)")
    k.add_argument("--follow", action="store_true", help="auto: it moves with the body (else it stands still)")

    k = ksub.add_parser("ambiguity", help="keep only the views whose mirror IoU is high: left/right ambiguous frames",
                        description="For every frame and camera, the IoU between the silhouette of the true pose "
                                    "and that of its left/right mirror; on the frames with at least --min-views "
                                    "views of IoU >= --min-iou only those views are kept. The IoUs and the chosen "
                                    "frames are recorded.")
    common(k), frames(k)
    k.add_argument("--min-iou", type=float, default=0.8, help="lowest mirror IoU of a kept view (default 0.8)")
    k.add_argument("--min-views", type=int, default=1, help="views a chosen frame needs (default 1)")

    k = ksub.add_parser("noise", help="segmentation errors: " + ", ".join(NOISE_KINDS),
                        description="Segmentation errors at a strength: " + "; ".join(
                            f"{n}: {m} in [{lo:g}, {hi:g}]" for n, (lo, hi, m) in NOISE_STRENGTH.items()) + ".")
    common(k), frames(k), cameras(k)
    k.add_argument("--noise", required=True, choices=NOISE_KINDS, help="kind of segmentation error")
    k.add_argument("--strength", required=True, type=float, help="strength (see above)")
    k.add_argument("--azimuth", type=float, help="shadow: light direction in degrees (default: from the seed)")

    k = ksub.add_parser("calibration", help="perturb the cameras the estimator reads (the truth keeps the true ones)",
                        description="Each chosen camera is turned by --rotation degrees about a random axis "
                                    "through its centre and moved by --translation mm in a random direction "
                                    "(both from the seed); silhouettes stay those of the true cameras.")
    common(k), cameras(k)
    k.add_argument("--rotation", type=float, default=0.0, help="degrees (default 0)")
    k.add_argument("--translation", type=float, default=0.0, help="mm (default 0)")
