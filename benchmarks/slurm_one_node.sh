#!/bin/bash
# A one-node SLURM cluster on this machine (slurmctld + slurmd on localhost), for
# tests/test_study.py::test_tiny_study_on_slurm and the study's --sbatch path. Debian 12's
# packages (slurm-wlm 22.05, munge 0.5.15); run as root. Idempotent: a second run changes
# nothing that is already right and (re)starts only what is not answering.
#
#   bash benchmarks/slurm_one_node.sh            # set up, start, check (sinfo, srun)
#   SLURM_JOB_NICE=0 bash benchmarks/slurm_one_node.sh   # jobs at normal priority
#   bash benchmarks/slurm_one_node.sh --stop     # stop the daemons (config kept)
#
# The node is this machine's short hostname with its CPUs and memory from `slurmd -C`;
# one partition "debug" (the default); select/cons_tres with CR_Core; proctrack/linuxproc
# and task/none (no cgroup set-up); no accounting; state under /var/spool/slurm{ctld,d},
# logs under /var/log/slurm. slurmd is started under `nice -n $SLURM_JOB_NICE` (default
# 19) and every job inherits that niceness (PropagatePrioProcess=0): on a shared machine
# the study's runs then take only idle CPU.
set -euo pipefail

NICE=${SLURM_JOB_NICE:-19}
CONF=/etc/slurm/slurm.conf
LOGDIR=/var/log/slurm
HOST=$(hostname -s)

say() { echo "slurm_one_node: $*"; }
die() { echo "slurm_one_node: $*" >&2; exit 1; }

[ "$(id -u)" = 0 ] || die "run as root"

if [ "${1:-}" = "--stop" ]; then
    for d in slurmd slurmctld; do
        if [ -f "/run/$d.pid" ] && kill -0 "$(cat /run/$d.pid)" 2>/dev/null; then
            kill "$(cat /run/$d.pid)" && say "stopped $d"
        fi
    done
    exit 0
fi

for c in slurmctld slurmd sinfo srun sbatch scontrol munged munge unmunge; do
    command -v "$c" >/dev/null || die "$c not found (apt-get install -y slurm-wlm munge)"
done

# --- munge: a key, its run directory, the daemon ------------------------------------
if [ ! -s /etc/munge/munge.key ]; then
    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile=/etc/munge/munge.key
    else
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    fi
    say "created /etc/munge/munge.key"
fi
chown munge:munge /etc/munge/munge.key
chmod 400 /etc/munge/munge.key
install -d -o munge -g munge -m 0755 /run/munge
install -d -o munge -g munge -m 0700 /var/log/munge /var/lib/munge
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    say "starting munged"
    runuser -u munge -- /usr/sbin/munged
    sleep 1
fi
munge -n | unmunge >/dev/null || die "munge does not round-trip a credential (munge -n | unmunge)"

# --- slurm.conf -----------------------------------------------------------------------
NODELINE=$(slurmd -C | head -1)   # NodeName=HOST CPUs=... RealMemory=...
case "$NODELINE" in NodeName=*) ;; *) die "slurmd -C printed: $NODELINE";; esac
NEW=$(cat <<CONF
# written by benchmarks/slurm_one_node.sh: a one-node cluster on $HOST
ClusterName=heapflow-one
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
PropagatePrioProcess=0
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$LOGDIR/slurmctld.log
SlurmdLogFile=$LOGDIR/slurmd.log
SlurmctldTimeout=30
SlurmdTimeout=60
InactiveLimit=0
MinJobAge=300
KillWait=30
$NODELINE State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
)
changed=0
if [ ! -f "$CONF" ] || [ "$(cat "$CONF")" != "$NEW" ]; then
    [ -f "$CONF" ] && ! grep -q '^# written by benchmarks/slurm_one_node.sh' "$CONF" \
        && cp "$CONF" "$CONF.before-heapflow" && say "kept the old $CONF as $CONF.before-heapflow"
    printf '%s\n' "$NEW" > "$CONF"
    changed=1
    say "wrote $CONF"
fi
install -d -m 0755 /var/spool/slurmctld /var/spool/slurmd "$LOGDIR"

running() { [ -f "/run/$1.pid" ] && kill -0 "$(cat "/run/$1.pid")" 2>/dev/null; }

# --- the daemons ------------------------------------------------------------------------
if running slurmctld && [ $changed = 1 ]; then
    kill "$(cat /run/slurmctld.pid)"; sleep 2; say "stopped slurmctld (config changed)"
fi
if running slurmd && [ $changed = 1 ]; then
    kill "$(cat /run/slurmd.pid)"; sleep 2; say "stopped slurmd (config changed)"
fi
if ! running slurmctld; then
    say "starting slurmctld"
    slurmctld
fi
for _ in $(seq 30); do scontrol ping 2>/dev/null | grep -q UP && break; sleep 1; done
scontrol ping | grep -q UP || die "slurmctld does not answer: $(scontrol ping 2>&1 | head -2)"
if ! running slurmd; then
    say "starting slurmd (jobs at nice $NICE)"
    nice -n "$NICE" slurmd
fi
for _ in $(seq 60); do
    state=$(sinfo -h -n "$HOST" -o %T 2>/dev/null | head -1)
    case "$state" in idle*|mixed*|allocated*) break;; down*|drain*) scontrol update \
        nodename="$HOST" state=resume 2>/dev/null || true;; esac
    sleep 1
done
sinfo
case "$state" in idle*|mixed*|allocated*) ;; *) die "node $HOST is '$state' (see $LOGDIR)";; esac
out=$(timeout 60 srun -N1 -n1 sh -c 'echo "$(hostname) nice $(nice)"') \
    || die "srun failed (see $LOGDIR)"
say "srun: $out"
