#!/usr/bin/env bash
# A private single-node Slurm for the test suite.
#
#   .ci/slurm.sh start DIR   install slurm-wlm and munge if missing, write a
#                            config under DIR, start the daemons, wait until
#                            the node is idle; prints the SLURM_CONF to export
#   .ci/slurm.sh stop DIR    stop only the daemons `start DIR` started
#
# It refuses to start where a Slurm it did not start is already running, so
# a developer's real cluster daemons are never touched. Needs root (the
# daemons run as root here, as in a container).
set -euo pipefail
cmd="${1:?usage: slurm.sh start|stop DIR}"
dir="${2:?usage: slurm.sh start|stop DIR}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
pids="$dir/started.pids"

stop() {
  [ -f "$pids" ] || return 0
  while read -r name pid; do
    if kill -0 "$pid" 2>/dev/null; then
      kill "$pid"
      for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
    fi
    echo "stopped $name ($pid)" >&2
  done < "$pids"
  rm -f "$pids"
}

if [ "$cmd" = stop ]; then
  stop
  exit 0
fi
[ "$cmd" = start ] || { echo "usage: slurm.sh start|stop DIR" >&2; exit 2; }

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  echo "installing slurm-wlm and munge (Debian packages)" >&2
  apt-get update -q >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >/dev/null
fi

# Ours from an earlier run that was not stopped: stop them first.
stop
if pgrep -x slurmctld >/dev/null || pgrep -x slurmd >/dev/null; then
  echo "refusing: a Slurm this script did not start is running here (pgrep slurmctld/slurmd)" >&2
  exit 1
fi

mkdir -p "$dir"/{state,spool,log}
host="$(hostname -s)"
# The node's real CPUs and sockets, memory capped below what it has.
node="$(slurmd -C | head -1 | sed -E 's/ *$//; s/RealMemory=[0-9]+/RealMemory=8000/')"
conf="$dir/slurm.conf"
cat > "$conf" <<CONF
ClusterName=sweep-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/affinity
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/log/jobcomp.txt
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/backfill
ReturnToService=2
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
DefMemPerCPU=1000
MaxArraySize=1001
MinJobAge=300
RequeueExit=85
$node State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF

: > "$pids"
# munge: reuse a running one (it is shared, stateless authentication);
# otherwise start one and stop it afterwards.
if ! munge -n >/dev/null 2>&1; then
  [ -s /etc/munge/munge.key ] || /usr/sbin/mungekey --create --force
  chown munge:munge /etc/munge/munge.key && chmod 600 /etc/munge/munge.key
  mkdir -p /run/munge && chown munge:munge /run/munge
  runuser -u munge -- /usr/sbin/munged
  for _ in $(seq 1 50); do munge -n >/dev/null 2>&1 && break; sleep 0.1; done
  echo "munged $(pgrep -x -n munged)" >> "$pids"
fi
/usr/sbin/slurmctld -f "$conf"
for _ in $(seq 1 50); do [ -s "$dir/slurmctld.pid" ] && break; sleep 0.1; done
echo "slurmctld $(cat "$dir/slurmctld.pid")" >> "$pids"
/usr/sbin/slurmd -f "$conf"
for _ in $(seq 1 50); do [ -s "$dir/slurmd.pid" ] && break; sleep 0.1; done
echo "slurmd $(cat "$dir/slurmd.pid")" >> "$pids"

export SLURM_CONF="$conf"
for _ in $(seq 1 100); do
  [ "$(sinfo -h -o %T 2>/dev/null)" = idle ] && { echo "$conf"; exit 0; }
  sleep 0.1
done
echo "the node did not become idle; see $dir/log/" >&2
exit 1
