"""Plain SLURM instead of Dask: two sbatch job arrays (the preparations, then the
branches, which wait for the whole first array) and a script that submits both. Each
array task runs one run of DIR/plan.json (``heapflow study-task``); run the study again
afterwards (any scheduler) to check the runs by digest and pool them."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..io.atomic import atomic_write_text
from .state import json_digest


def _array(name: str, n: int, kind: str, outdir: Path, study, log: Path) -> str:
    r = study.resources
    lines = ["#!/bin/bash", f"#SBATCH --job-name=heapflow-{name}", f"#SBATCH --array=0-{n - 1}",
             f"#SBATCH --cpus-per-task={r.threads}", f"#SBATCH --mem={r.memory.replace(' ', '')}",
             f"#SBATCH --time={r.walltime}", f"#SBATCH --output={log}/%x-%a.out"]
    if r.partition:
        lines.append(f"#SBATCH --partition={r.partition}")
    if r.account:
        lines.append(f"#SBATCH --account={r.account}")
    lines += [f"#SBATCH {x.removeprefix('#SBATCH').strip()}" for x in r.job_extra]
    lines += ["set -euo pipefail",
              f"exec {shlex.quote(sys.executable)} -m heapflow.cli study-task "
              f"{shlex.quote(str(outdir))} --kind {kind} --index \"$SLURM_ARRAY_TASK_ID\""]
    return "\n".join(lines) + "\n"


def write_sbatch(plan, outdir, folder) -> list[Path]:
    """Write ``prepare.sbatch``, ``branch.sbatch`` and ``submit.sh`` into ``folder`` (and
    into ``outdir`` the study's state, every run's config and plan.json, under the study's
    lock and with its checks: a change to a run the study made is refused). Returns the
    paths."""
    from ..io.lock import RunLock
    from .execute import check_study_folder, open_state

    outdir, folder = Path(outdir).resolve(), Path(folder)
    check_study_folder(outdir)
    with RunLock(outdir, what="study"):
        state = open_state(plan, outdir)
        for r in plan.runs:
            rec = state.runs.get(r.name, {})
            if rec.get("status") != "done":
                state.runs[r.name] = dict(rec, kind=r.kind, status="submitted",
                                          config_digest=json_digest(r.config))
        state.save()
    n_prep = sum(r.kind == "prepare" for r in plan.runs)
    n_branch = len(plan.runs) - n_prep
    log = outdir / "logs"
    log.mkdir(parents=True, exist_ok=True)
    paths = [folder / "prepare.sbatch", folder / "branch.sbatch", folder / "submit.sh"]
    atomic_write_text(paths[0], _array("prepare", n_prep, "prepare", outdir, plan.study, log))
    atomic_write_text(paths[1], _array("branch", n_branch, "branch", outdir, plan.study, log))
    atomic_write_text(paths[2], "#!/bin/bash\nset -euo pipefail\ncd \"$(dirname \"$0\")\"\n"
                      "prep=$(sbatch --parsable prepare.sbatch)\n"
                      "echo \"prepare: job ${prep%%;*}\"\n"
                      "branch=$(sbatch --parsable --dependency=afterok:${prep%%;*} "
                      "branch.sbatch)\n"
                      "echo \"branch: job ${branch%%;*} (after ${prep%%;*})\"\n"
                      f"echo \"then: heapflow study {plan.study.source} -o {outdir}\"\n")
    paths[2].chmod(0o755)
    return paths
