"""The paper's published numbers (Tables 6 and 7), to print ours beside them.

Copied from shared/paper/hdrl-bee-foraging.txt, sec. 5. These are the paper's results and
not ours; ours always come from the study's records.
"""

from __future__ import annotations

from .stats import METRICS, Cells
from .tables import LITERAL, Table, literal_note, name

# T: (DDQN pollen mean, std), (PG mean, std), MILP pollen — Table 6
TABLE6 = {
    100: ((783.0, 26.9), (657.0, 43.8), 1011.0),
    200: ((749.0, 53.7), (964.0, 137.2), 1098.5),
    300: ((771.0, 91.9), (983.5, 31.8), 1100.5),
    400: ((671.0, 77.8), (1029.0, 17.0), 971.0),
    500: ((752.5, 55.9), (1024.5, 0.7), 1010.5),
    600: ((738.0, 17.0), (1153.5, 16.3), 1045.0),
    700: ((783.0, 14.1), (1223.0, 63.6), 1071.0),
    800: ((766.0, 2.8), (1264.5, 98.3), 1073.5),
    900: ((715.0, 18.4), (1193.0, 66.5), 1045.0),
    1000: ((733.5, 12.0), (1159.5, 10.6), 1004.0),
}
# T: (DDQN, PG) harvest efficiency %, (DDQN, PG) % of MILP, (DDQN, PG) HD% — Table 7
TABLE7 = {
    100: ((51.8, 43.5), (77.4, 65.0), (46.6, 26.7)),
    200: ((49.1, 63.2), (68.2, 87.8), (40.4, 40.4)),
    300: ((50.0, 63.7), (70.1, 89.4), (44.3, 39.6)),
    400: ((44.7, 68.5), (69.1, 106.0), (44.1, 47.7)),
    500: ((50.8, 69.2), (74.5, 101.4), (45.6, 50.5)),
    600: ((49.6, 77.5), (70.6, 110.4), (45.0, 59.5)),
    700: ((52.1, 81.5), (73.1, 114.2), (47.2, 66.7)),
    800: ((50.5, 83.4), (71.4, 117.8), (42.2, 62.2)),
    900: ((47.6, 79.4), (68.4, 114.2), (41.2, 65.8)),
    1000: ((49.3, 78.0), (73.1, 115.5), (43.4, 61.9)),
}


def beside_the_paper(cells: Cells, models: list[str]) -> Table:
    """One row per horizon: the paper's DDQN, PG and MILP pollen (with our literal reading of
    that MILP beside its column, when the study has it) and % of MILP, then ours."""
    pollen = METRICS["pollen"]
    ours = [m for m in models if any(cells.has(m, t) for t in cells.horizons)]
    literal = LITERAL in ours
    rest = [m for m in ours if m != LITERAL]
    header = (["T", "paper DDQN", "paper PG", "paper MILP"]
              + ([f"ours {name(LITERAL)}"] if literal else [])
              + ["paper DDQN % of MILP", "paper PG % of MILP"] + [f"ours {name(m)}" for m in rest])
    if "milp_paper" in ours:
        header += [f"ours {name(m)} % of MILP" for m in ours if m != "milp_paper"]
    # the paper's "% of MILP" read literally: our policies against the literal MILP
    against_literal = [m for m in rest if not m.startswith("milp_")] if literal else []
    header += [f"ours {name(m)} % of {name(LITERAL)}" for m in against_literal]
    rows, csv_rows = [], []
    for T in cells.horizons:
        ref = TABLE6.get(T)
        stats = {m: cells.mean_std(m, T, pollen) for m in ours}
        row = [str(T)]
        if ref:
            (d, ds), (p, ps), milp = ref
            row += [f"{d:.1f} ± {ds:.1f}", f"{p:.1f} ± {ps:.1f}", f"{milp:.1f}"]
        else:
            row += ["–"] * 3
        if literal:
            row.append(_mean_std(stats[LITERAL]))
        if ref:
            pct = TABLE7[T][1]
            row += [f"{pct[0]:.1f}", f"{pct[1]:.1f}"]
        else:
            row += ["–"] * 2
        row += [_mean_std(stats[m]) for m in rest]
        if "milp_paper" in ours:
            base = stats["milp_paper"][0]
            row += [f"{100 * stats[m][0] / base:.1f}" if base else "–"
                    for m in ours if m != "milp_paper"]
        base = stats[LITERAL][0] if literal else 0.0
        row += [f"{100 * stats[m][0] / base:.1f}" if base else "–" for m in against_literal]
        rows.append(row)
        csv_rows += [[T, m, *stats[m]] for m in ours]
    notes = [("Paper: Tables 6 and 7 of the paper (its DDQN, PG and MILP). Ours: this study, "
              "mean ± std over scenarios × runs; % of MILP is mean pollen over the paper "
              "MILP's mean on the same scenarios.")]
    if literal:
        notes.append(literal_note())
    return Table("Pollen beside the paper's Tables 6-7", header, rows, notes,
                 ["T", "model", "pollen_mean", "pollen_std"], csv_rows)


def _mean_std(stat: tuple[float, float]) -> str:
    return "–" if stat[0] != stat[0] else f"{stat[0]:.1f} ± {stat[1]:.1f}"
