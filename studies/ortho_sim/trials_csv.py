"""``sim_results.json`` of ``zoo simulate`` -> one CSV row per grasp (the trials tables of this folder).

    python studies/ortho_sim/trials_csv.py RUN_DIR/sim_results.json OUT.csv
"""
import csv
import json
import sys


def main(src: str, dst: str) -> int:
    result = json.load(open(src))
    with open(dst, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["object", "trial", "x", "y", "yaw", "success", "reason", "approach_x", "approach_y", "approach_z",
                    "tcp_x", "tcp_y", "tcp_z", "opening"])
        for a in result["attempts"]:
            g = a.get("grasp") or {}
            if g:
                rot = g.get("rotation")
                approach = [-rot[2], -rot[5], -rot[8]] if rot is not None else [0.0, 0.0, -1.0]
                cells = [round(v, 4) for v in approach + list(g["position"]) + [g["opening"]]]
            else:
                cells = [""] * 7
            w.writerow([a["object"], a["trial"], *[round(v, 4) for v in a["object_pose"]], int(a["success"]), a["reason"],
                        *cells])
    return 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:3]))
