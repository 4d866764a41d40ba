#!/usr/bin/env bash
# A single-node Slurm on this machine, for CI (run as root):
#   ci-slurm.sh install   Debian's slurmctld, slurmd, slurm-client and munge, if missing
#   ci-slurm.sh start     a munge key, munged, a generated slurm.conf, slurmctld and slurmd
#   ci-slurm.sh test      the demo sequence as an array of 4 tasks (sbatch --wait) against one
#                         process rendering the same frames: the outputs must be byte-identical
#   ci-slurm.sh stop      stop the daemons
# State lives in $SKIN_SLURM_DIR (default /tmp/skin-slurm). Nothing else in the suite needs Slurm.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
d=${SKIN_SLURM_DIR:-/tmp/skin-slurm}
export SLURM_CONF=$d/slurm.conf

install() {
    if ! command -v slurmctld >/dev/null || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd slurm-client munge >/dev/null
    fi
}

start() {
    mkdir -p "$d/state" "$d/spool" /run/munge /var/log/munge /var/lib/munge
    if [ ! -s /etc/munge/munge.key ]; then
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    fi
    chown -R munge:munge /etc/munge /run/munge /var/log/munge /var/lib/munge
    chmod 0400 /etc/munge/munge.key
    if ! pgrep -x munged >/dev/null; then
        runuser -u munge -- /usr/sbin/munged
    fi
    host=$(hostname -s)
    cat > "$SLURM_CONF" <<CONF
ClusterName=skin-ci
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
StateSaveLocation=$d/state
SlurmdSpoolDir=$d/spool
SlurmctldPidFile=$d/slurmctld.pid
SlurmdPidFile=$d/slurmd.pid
SlurmctldLogFile=$d/slurmctld.log
SlurmdLogFile=$d/slurmd.log
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    slurmctld -f "$SLURM_CONF"
    slurmd -f "$SLURM_CONF"
    for _ in $(seq 1 60); do
        if sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
            return 0
        fi
        sleep 0.5
    done
    echo "ci-slurm: the node did not come up; logs in $d" >&2
    tail -20 "$d/slurmctld.log" "$d/slurmd.log" >&2 || true
    return 1
}

stop() {
    scancel --user=root >/dev/null 2>&1 || true
    scontrol shutdown >/dev/null 2>&1 || true
    for _ in $(seq 1 20); do
        pgrep -x slurmctld >/dev/null || pgrep -x slurmd >/dev/null || break
        sleep 0.25
    done
    pkill -x slurmd 2>/dev/null || true
    pkill -x slurmctld 2>/dev/null || true
    pkill -x munged 2>/dev/null || true
}

test_array() {
    cargo build --release -q --bin skin-frame --bin skin-demo
    work=$(mktemp -d "$d/test.XXXXXX")
    # The demo writes the bust's cache and its 8-frame sequence.
    target/release/skin-demo "$work/demo" >/dev/null
    scene=fixtures/demo-scene.toml
    common=(--cache "$work/demo/bust.skc" --mesh "$work/demo/bust.####.glb" --frames 1-8 --scene "$scene" --shadow-res 512)
    mkdir -p "$work/one" "$work/farm"
    target/release/skin-frame "${common[@]}" -o "$work/one/img.####.png" --dump-points "$work/one/pts.####.csv" >/dev/null
    SKIN_FRAME="$root/target/release/skin-frame" CACHE="$work/demo/bust.skc" MESH="$work/demo/bust.####.glb" \
        FRAMES=1-8 OUT="$work/farm/img.####.png" LOG_DIR="$work/logs" \
        SKIN_FRAME_ARGS="--scene $root/$scene --shadow-res 512 --dump-points $work/farm/pts.####.csv" \
        sbatch --wait --array=0-3 --chdir="$work" --export=ALL --quiet examples/slurm/render-shot.sbatch || {
        echo "ci-slurm: the job array failed; task logs:" >&2
        tail -n 20 "$work"/slurm-*.out >&2 || true
        exit 1
    }
    n=0
    for f in "$work"/one/*; do
        cmp "$f" "$work/farm/$(basename "$f")"
        n=$((n + 1))
    done
    [ "$(ls "$work/farm" | wc -l)" -eq "$n" ] || { echo "ci-slurm: the array wrote other files than one process" >&2; exit 1; }
    lines=$(cat "$work"/logs/progress.*.jsonl | wc -l)
    [ "$lines" -eq 8 ] || { echo "ci-slurm: $lines progress lines, expected 8" >&2; exit 1; }
    echo "ci-slurm: 4 array tasks wrote $n files byte-identical to one process"
    rm -rf "$work"
}

case "${1:-}" in
    install) install ;;
    start) start ;;
    stop) stop ;;
    test) test_array ;;
    *) echo "usage: $0 install|start|test|stop" >&2; exit 2 ;;
esac
