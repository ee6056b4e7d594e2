#!/usr/bin/env bash
# Pulling cpdrl workers on a SLURM cluster: a job array whose every task runs pulling workers against
# the teacher's endpoint. Each worker asks the teacher for the next waiting run of the job, trains it in
# a fresh process, and asks again; when the teacher says the job is done, the worker exits 0 and the
# task ends. No task is tied to a run: submit as many tasks as you like, before or after the teacher.
#
# On the teacher's host (its address 10.0.0.1 here; it writes every finished run's record there):
#     cpdrl sweep configs/point_mass_paper.toml --seeds 1-10 --listen tcp/0.0.0.0:7447
# From a login node, in the repository (its .venv on a filesystem the nodes share):
#     CPDRL_TEACHER=tcp/10.0.0.1:7447 sbatch deploy/slurm/workers.sbatch
#     CPDRL_TEACHER=tcp/10.0.0.1:7447 sbatch --array=0-19 --cpus-per-task=1 deploy/slurm/workers.sbatch
#
# Environment (sbatch passes the submitting shell's on by default):
#   CPDRL_TEACHER            the teacher's endpoint (required)
#   CPDRL                    the cpdrl command (default: .venv/bin/cpdrl of the submit directory, else cpdrl)
#   CPDRL_WORKERS_PER_TASK   pulling workers per task (default: the CPUs the task may run on, as
#                            sched_getaffinity gives them: one run per core)
#   CPDRL_OUT                where the workers' student checkpoints go (default runs/worker)
#   CPDRL_NAMESPACE          the job's namespace (default "default", as in the job's TOML)
#   CPDRL_WORKER_ARGS        more `cpdrl worker` options, e.g. "--zenoh-config deploy/zenoh/worker-tls.json5"
#
#SBATCH --job-name=cpdrl-workers
#SBATCH --array=0-4
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --mem-per-cpu=3G
#SBATCH --time=12:00:00
#SBATCH --output=cpdrl-workers-%A_%a.out
set -euo pipefail

: "${CPDRL_TEACHER:?set CPDRL_TEACHER to the endpoint of the teacher, e.g. tcp/10.0.0.1:7447}"
cd "${SLURM_SUBMIT_DIR:-.}"
default_cpdrl=cpdrl
[ -x .venv/bin/cpdrl ] && default_cpdrl=.venv/bin/cpdrl
read -r -a cpdrl <<< "${CPDRL:-$default_cpdrl}"
read -r -a extra <<< "${CPDRL_WORKER_ARGS:-}"
# The CPUs this task may run on (Slurm's task/affinity sets them; nproc reads sched_getaffinity, unless
# OMP_NUM_THREADS or OMP_THREAD_LIMIT tell it otherwise).
cpus=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)
workers=${CPDRL_WORKERS_PER_TASK:-$cpus}
echo "cpdrl-workers: task ${SLURM_ARRAY_TASK_ID:-0} on $(hostname): $workers pulling workers," \
     "$cpus CPUs ($(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/self/status))"

pids=()
trap 'kill -TERM "${pids[@]}" 2>/dev/null || true; wait; exit 143' TERM INT
for i in $(seq 1 "$workers"); do
    "${cpdrl[@]}" worker --connect "$CPDRL_TEACHER" --namespace "${CPDRL_NAMESPACE:-default}" \
        --out "${CPDRL_OUT:-runs/worker}" ${extra[@]+"${extra[@]}"} &  # each one's id: <host>-<pid>
    pids+=($!)
done
status=0
for pid in "${pids[@]}"; do
    wait "$pid" || status=$?
done
exit "$status"
