#!/usr/bin/env bash
# Run the whole ROS 2 simulation: every node (sim_clock, bs_agent, channel, uav, target,
# metrics) as its own process with the params file, wait for the metrics summary, print it.
# Every process started here is stopped on exit, error or Ctrl-C; the exit code is non-zero
# if any node failed. A node that dies is respawned (uav_goal_comm/runtime/supervisor.py): the
# graph restarts and resumes at the last whole episode, with the same records.
#
# usage: launch_scripts/run_all.sh [options] [name:=value ...]
#   --policy NAME       p_controller (default) | predictive | speed_tiered | dqn |
#                       velocity_oracle | random: uav_goal_comm/core/registry.py (or policy:=NAME)
#   --kp KP             the policy's gain Kp (p_controller, predictive, speed_tiered)  (or kp:=KP)
#   --persistence A     the feed-forward gain a (predictive, speed_tiered)  (or persistence:=A)
#   --k-max K           fixed K_max (p_controller, predictive, velocity_oracle)  (or k_max:=K)
#   --k-by-speed LIST   speed_tiered: K_max per speed level, e.g. 1,1,1,2,3  (or k_by_speed:=LIST)
#                       (a gain the policy does not take is refused at start, never ignored)
#   --checkpoint FILE   DQN checkpoint (default: the best shipped, DeepP+)  (or checkpoint:=FILE)
#   --episodes N        episodes to run (default: the params file's)    (or episodes:=N)
#   --seed S            master seed (a scenario override)               (or seed:=S)
#   --set KEY=VALUE     scenario override, repeatable (e.g. --set timing.episode_ttis=20)
#   --namespace NS      run every node under /NS (and its clock on /NS/clock)
#   --domain-id ID      ROS_DOMAIN_ID for this run (default: $ROS_DOMAIN_ID or 0)
#   --params FILE       ROS params file (default: config/ros_params.yaml)
#   --output-dir DIR    where metrics writes ttis.jsonl / summary.json and the node logs go
#                       (default: results/ros/<policy>_seed<S>_<time>)
#   --executor NAME     events (default) | single_threaded
#   --records FORMAT    jsonl (default: ttis.jsonl, every sub-sample position, ~1.3 kB per TTI)
#                       | compact (ttis.bin, 157 B per TTI: uav_goal_comm/graph/records.py)
#   --timeout S         give up after S wall seconds (default 0 = no limit)
#   --tolerate NODE     let node NODE publish on the lock-step topics beside the six (a test's
#                       fuzzer); repeatable. Any other extra publisher fails the run
#   --respawn           (default with all six nodes) when a node dies (killed by any signal,
#                       SIGKILL too, or stopped/hung past liveness_timeout_s), restart every
#                       node to resume the run at its last whole episode (same records)
#   --no-respawn        (default with --nodes) the first death fails the run
#   --max-restarts N    restarts each node may cause before the run fails (default 3)
#   --grace S           when a node fails, wait up to S wall seconds for the others to stop
#                       on their own (the clock aborts the run, metrics writes the partial
#                       summary) before stopping them (default 20); none when the run
#                       never started (a node could not start): they are stopped at once
#   --stop-timeout S    on Ctrl-C / SIGTERM / --timeout, wait up to S wall seconds for the
#                       supervisor's orderly stop of the nodes; past it, stop the nodes of
#                       its pids file here (SIGINT: metrics writes the partial summary;
#                       SIGKILL 10 s later), then SIGKILL the supervisor (default 20)
#   --nodes LIST        start only these nodes, comma-separated (default: all six); the
#                       others run elsewhere, e.g. another host on the same domain id:
#                       --nodes sim_clock,bs_agent,metrics here, --nodes channel,uav,target
#                       there (see docs/explanation/ros_graph.md, "Two hosts")
#   --record            record the run (the default; with --nodes: where sim_clock runs)
#   --no-record         do not record the run (default: a rosbag2 bag, metadata.yaml + MCAP,
#                       of every topic in <output dir>/bag, by the recorder node; with
#                       --nodes, the graph's one recorder runs where sim_clock runs)
#   --no-plot           do not draw the run's PNGs (default: uav-goal-comm plot <output dir>)
#   --viz               also start the viz node: visualization_msgs/MarkerArray on viz/markers
#                       (BS, UAV, target, d_th circle) for RViz / Foxglove, recorded too
#                       (with --nodes: where sim_clock runs)
#   --uavs M            the fleet graph (nodes/fleet.py, docs/how-to/fleet.md) with M UAV-target
#                       pairs: /uav<i>/uav, /target<i>/target, /bs<b>/bs_agent (default 1)
#   --base-stations N   ... and N base stations (default 1; 2 and 4 get the fleet study's
#                       positions unless --set fleet.base_station_positions_m=... says)
#                       (--uavs 1 --base-stations 1: today's graph, unchanged)
#   --fleet-graph       the fleet graph even with one UAV and one BS (a benchmark's M = 1)
#   --wait-subscribers N  every publisher also waits for N more subscribers on each of its
#                       topics but sim/ready before the run starts (e.g. a `ros2 topic echo`
#                       on every topic, started first); a short run can end before they match
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/.." && pwd)  # a checkout, or <prefix>/share/uav_goal_comm when installed
venv=${UAV_GOAL_COMM_VENV:-$root/.venv}
python=$venv/bin/python
[[ -x $python ]] || python=$(command -v python3 || true)
nodes=(sim_clock channel uav target metrics bs_agent)

policy=p_controller checkpoint='' kp='' persistence='' k_max='' k_by_speed='' episodes='' seed='' namespace='' executor='' subset=''
domain_id=${ROS_DOMAIN_ID:-0} timeout_s=0 output_dir='' grace_s=20 stop_timeout_s=20 record=1 plot=1 viz=0
wait_subscribers=0 respawn='' max_restarts=3 record_format=jsonl uavs=1 base_stations=1
fleet_graph=0
params=$root/config/ros_params.yaml
[[ -f $params ]] || params=$root/share/uav_goal_comm/config/ros_params.yaml
overrides=() tolerated=()

die() { echo "run_all: $*" >&2; exit 2; }
need() { [[ $# -ge 2 && -n $2 ]] || die "option $1 needs a value"; }
while [[ $# -gt 0 ]]; do
  case $1 in
    --policy) need "$@"; policy=$2; shift 2 ;;
    --checkpoint) need "$@"; checkpoint=$2; shift 2 ;;
    --kp) need "$@"; kp=$2; shift 2 ;;
    --persistence) need "$@"; persistence=$2; shift 2 ;;
    --k-max) need "$@"; k_max=$2; shift 2 ;;
    --k-by-speed) need "$@"; k_by_speed=$2; shift 2 ;;
    --episodes) need "$@"; episodes=$2; shift 2 ;;
    --seed) need "$@"; seed=$2; shift 2 ;;
    --set) need "$@"; overrides+=("$2"); shift 2 ;;
    --namespace) need "$@"; namespace=${2#/}; shift 2 ;;
    --domain-id) need "$@"; domain_id=$2; shift 2 ;;
    --params) need "$@"; params=$2; shift 2 ;;
    --output-dir) need "$@"; output_dir=$2; shift 2 ;;
    --executor) need "$@"; executor=$2; shift 2 ;;
    --records) need "$@"; record_format=$2; shift 2 ;;
    --timeout) need "$@"; timeout_s=$2; shift 2 ;;
    --grace) need "$@"; grace_s=$2; shift 2 ;;
    --stop-timeout) need "$@"; stop_timeout_s=$2; shift 2 ;;
    --nodes) need "$@"; subset=$2; shift 2 ;;
    --respawn) respawn=1; shift ;;
    --no-respawn) respawn=0; shift ;;
    --max-restarts) need "$@"; max_restarts=$2; shift 2 ;;
    --record) record=1; shift ;;
    --no-record) record=0; shift ;;
    --no-plot) plot=0; shift ;;
    --viz) viz=1; shift ;;
    --wait-subscribers) need "$@"; wait_subscribers=$2; shift 2 ;;
    --tolerate) need "$@"; tolerated+=("$2"); shift 2 ;;
    --uavs) need "$@"; uavs=$2; shift 2 ;;
    --base-stations) need "$@"; base_stations=$2; shift 2 ;;
    --fleet-graph) fleet_graph=1; shift ;;
    policy:=*) policy=${1#*:=}; shift ;;
    checkpoint:=*) checkpoint=${1#*:=}; shift ;;
    kp:=*) kp=${1#*:=}; shift ;;
    persistence:=*) persistence=${1#*:=}; shift ;;
    k_max:=*) k_max=${1#*:=}; shift ;;
    k_by_speed:=*) k_by_speed=${1#*:=}; shift ;;
    episodes:=*) episodes=${1#*:=}; shift ;;
    seed:=*) seed=${1#*:=}; shift ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done

[[ $episodes == '' || $episodes =~ ^[1-9][0-9]*$ ]] || die "--episodes must be a positive integer, got '$episodes'"
[[ $seed == '' || $seed =~ ^[0-9]+$ ]] || die "--seed must be a non-negative integer, got '$seed'"
number='^[0-9]+([.][0-9]*)?([eE][-+]?[0-9]+)?$'
[[ $kp == '' || $kp =~ $number ]] || die "--kp must be a non-negative number, got '$kp'"
[[ $persistence == '' || $persistence =~ $number ]] || die "--persistence must be a non-negative number, got '$persistence'"
[[ $k_max == '' || $k_max =~ ^[1-9][0-9]*$ ]] || die "--k-max must be a positive integer, got '$k_max'"
[[ $k_by_speed == '' || $k_by_speed =~ ^[1-9][0-9]*(,[1-9][0-9]*)*$ ]] || die "--k-by-speed must be a comma-separated list of positive integers, got '$k_by_speed'"
[[ $domain_id =~ ^[0-9]+$ ]] && (( domain_id <= 232 )) || die "--domain-id must be 0..232, got '$domain_id'"
[[ $timeout_s =~ ^[0-9]+$ ]] || die "--timeout must be whole seconds, got '$timeout_s'"
[[ $grace_s =~ ^[0-9]+$ ]] || die "--grace must be whole seconds, got '$grace_s'"
[[ $stop_timeout_s =~ ^[0-9]+$ ]] ||
  die "--stop-timeout must be whole seconds, got '$stop_timeout_s'"
[[ $max_restarts =~ ^[0-9]+$ ]] || die "--max-restarts must be a non-negative integer, got '$max_restarts'"
[[ $wait_subscribers =~ ^[0-9]+$ ]] && (( wait_subscribers <= 15 )) || die "--wait-subscribers must be 0..15, got '$wait_subscribers'"
[[ $record_format == jsonl || $record_format == compact ]] || die "--records must be jsonl or compact, got '$record_format'"
[[ -f $params ]] || die "params file not found: $params"
[[ $uavs =~ ^[1-9][0-9]*$ ]] || die "--uavs must be a positive integer, got '$uavs'"
[[ $base_stations =~ ^[1-9][0-9]*$ ]] || die "--base-stations must be a positive integer, got '$base_stations'"
if [[ $uavs != 1 || $base_stations != 1 ]]; then fleet_graph=1; fi
if [[ $fleet_graph == 1 ]]; then
  # the fleet graph (nodes/fleet.py): no recorder, no plots, jsonl records; respawn only
  # with --respawn (a fleet process that finds an intruder ends itself: respawned, the run
  # would go on instead of failing)
  [[ $record_format == jsonl ]] || die "--records compact: the fleet graph writes jsonl only"
  [[ -z $subset ]] || die "--nodes: the fleet graph runs all its processes here"
  [[ -n $respawn ]] || respawn=0
  record=0 plot=0
  overrides=("fleet.uavs=$uavs" "fleet.base_stations=$base_stations" "${overrides[@]}")
  if [[ $base_stations != 1 && " ${overrides[*]} " != *" fleet.base_station_positions_m="* ]]; then
    case $base_stations in  # the fleet study's geometries (experiments/studies/fleet.py)
      2) overrides+=("fleet.base_station_positions_m=[[0.0, 0.0, 0.0], [140.0, 140.0, 0.0]]") ;;
      4) overrides+=("fleet.base_station_positions_m=[[0.0, 0.0, 0.0], [140.0, 0.0, 0.0], [0.0, 140.0, 0.0], [140.0, 140.0, 0.0]]") ;;
      *) die "--base-stations $base_stations: give their positions with --set fleet.base_station_positions_m=[[x, y, z], ...]" ;;
    esac
  fi
fi
[[ -n $python && -x $python ]] || die "no Python: run launch_scripts/setup.sh first"
if [[ -n $subset ]]; then
  IFS=, read -ra wanted <<<"$subset"
  for w in "${wanted[@]}"; do
    [[ " ${nodes[*]} " == *" $w "* ]] || die "--nodes: unknown node '$w' (known: ${nodes[*]})"
  done
  chosen=()
  for node in "${nodes[@]}"; do [[ " ${wanted[*]} " == *" $node "* ]] && chosen+=("$node"); done
  [[ ${#chosen[@]} -gt 0 ]] || die "--nodes: no node named in '$subset'"
  nodes=("${chosen[@]}")
fi
has_node() { [[ " ${nodes[*]} " == *" $1 "* ]]; }
# The observers (recorder, viz) are one per graph, started with the clock: every publisher
# waits for exactly extra_subscribers recorders and viz_subscribers viz, so with --nodes on
# two hosts a second recorder would let a publisher start before a real reader matched (and
# might itself match too late to hear the run end). The other host passes the same --record /
# --viz, so its publishers wait for them too, and starts neither.
observers_here=0 recording=0
has_node sim_clock && observers_here=1
# a resume restarts the whole graph, so respawn needs all six here (--nodes: off unless asked)
[[ -n $respawn ]] || { [[ -n $subset ]] && respawn=0 || respawn=1; }

# where the node executables are: colcon/ament (lib/uav_goal_comm) or the venv (bin)
bin_dir=${UAV_GOAL_COMM_BIN:-}
if [[ -z $bin_dir ]]; then
  if [[ -x $root/../../lib/uav_goal_comm/sim_clock ]]; then  # colcon / ament install
    bin_dir=$(cd "$root/../../lib/uav_goal_comm" && pwd)
  else bin_dir=$venv/bin; fi
fi
for node in "${nodes[@]}"; do
  [[ -x $bin_dir/$node ]] || die "node executable $bin_dir/$node missing: run launch_scripts/setup.sh"
done

[[ -n $seed ]] && overrides+=("seed=$seed")
if [[ -z $output_dir ]]; then
  output_dir=results/ros/${policy}_seed${seed:-default}_$(date -u +%Y%m%dT%H%M%SZ)_$$
fi
mkdir -p "$output_dir"
output_dir=$(cd "$output_dir" && pwd)
rm -f "$output_dir/summary.json" "$output_dir/pids" "$output_dir/ttis.jsonl" "$output_dir/ttis.bin"
rm -rf "$output_dir/bag" "$output_dir/plots"

export ROS_DOMAIN_ID=$domain_id
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
unset ROS_LOCALHOST_ONLY

# This run's options as a second params file: it overrides the first, also where the first
# has node-specific sections (a plain `-p` would lose against those).
run_params=$output_dir/run_params.yaml
q() { [[ $1 != *"'"* ]] || die "quotes are not allowed in '$1'"; printf "'%s'" "$1"; }
{
  echo '/**:'
  echo '  ros__parameters:'
  echo "    extra_subscribers: $record"  # publishers wait for the recorder too
  echo "    observer_subscribers: $wait_subscribers"  # and for --wait-subscribers
  echo "    viz_subscribers: $viz"  # the pose publishers wait for viz (--viz)
  if [[ ${#overrides[@]} -gt 0 ]]; then
    list=''
    for o in "${overrides[@]}"; do
      [[ $o == *=* ]] || die "bad --set '$o' (want section.key=value)"
      list+="${list:+, }$(q "$o")"
    done
    echo "    scenario_overrides: [$list]"
  fi
  [[ -n $executor ]] && echo "    executor: $(q "$executor")"
  echo '/**/sim_clock:'
  echo '  ros__parameters:'
  echo "    use_sim_time: false"
  [[ -n $episodes ]] && echo "    episodes: $episodes"
  echo "    output_dir: $(q "$output_dir")"  # the partial summary, if metrics dies
  if [[ ${#tolerated[@]} -gt 0 ]]; then
    list=''
    for t in "${tolerated[@]}"; do list+="${list:+, }$(q "$t")"; done
    echo "    tolerated_publishers: [$list]"
  fi
  echo '/**/viz:'
  echo '  ros__parameters:'
  echo "    markers_subscribers: $record"  # viz reads the poses once the recorder hears it
  [[ $fleet_graph == 1 ]] && echo "    fleet: true"  # every UAV, target and BS
  echo '/**/bs_agent:'
  echo '  ros__parameters:'
  echo "    policy: $(q "$policy")"
  [[ -n $checkpoint ]] && echo "    checkpoint: $(q "$checkpoint")"
  # floats as floats (a YAML 1 would be an integer, which a double parameter refuses)
  [[ -n $kp ]] && echo "    kp: $("$python" -c 'import sys; print(float(sys.argv[1]))' "$kp")"
  [[ -n $persistence ]] && echo "    persistence: $("$python" -c 'import sys; print(float(sys.argv[1]))' "$persistence")"
  [[ -n $k_max ]] && echo "    k_max: $k_max"
  [[ -n $k_by_speed ]] && echo "    k_by_speed: [${k_by_speed//,/, }]"
  echo '/**/metrics:'
  echo '  ros__parameters:'
  echo "    output_dir: $(q "$output_dir")"
  echo "    run_label: $(q "$policy")"
  echo "    record_format: $record_format"
} >"$run_params"

ros_args=(--ros-args --params-file "$params" --params-file "$run_params")
if [[ -n $namespace ]]; then
  ros_args+=(-r "__ns:=/$namespace" -r "/clock:=/$namespace/clock")
fi

declare -A pid_of=()
# A tenth of a second, waited in this shell itself: `read -t` on a pipe that never delivers
# (nap_fd, opened once here). The waits of the run and of its stop start no child process,
# because a signal that reaches bash while it waits for a child can be lost: a command
# substitution's forked shell may take a Ctrl-C for itself, and a child that exits normally
# after a SIGINT counts as one that handled it (a rehearsal under load lost a second Ctrl-C
# 4 times in 43 while this script waited in `$(seq ...)` and `sleep 0.1`). In `read -t` a
# trapped signal runs its trap at once.
exec {nap_fd}<> <(:)
# The script's own stdout and stderr, kept for the traps. A trap runs inside the command it
# interrupted, with that command's redirections: a second Ctrl-C taken while `running` read
# /proc with `2>/dev/null` had its note written to /dev/null (rehearsal 67; a Ctrl-C taken
# there first would have lost the whole stop's output). So every trap writes to these fds,
# which the children do not inherit.
exec {out_fd}>&1 {err_fd}>&2
nap() { read -r -t 0.1 -u "$nap_fd" _nap_line || true; }
# Stop the observers: viz at once, the recorder after up to $1 s in which it drains its queue
# and exits by itself (it closes the bag once the run is over and its topics are quiet);
# with SIGTERM: rclpy handles it, and unlike SIGINT it is not ignored by background jobs of
# a non-interactive shell; SIGKILL after $2 s (default 30). Returns non-zero if one did not
# stop cleanly.
stop_observers() {
  local rc=0 name i drain_s=${1:-0} term_s=${2:-30}
  for name in viz recorder; do
    local pid=${pid_of[$name]:-}
    [[ -n $pid ]] || continue
    if [[ $name == recorder ]]; then
      for ((i = 0; i < drain_s * 10; i++)); do running "$pid" || break; nap; done
    fi
    running "$pid" && { kill -TERM "$pid" 2>/dev/null || true; }
    for ((i = 0; i < term_s * 10; i++)); do running "$pid" || break; nap; done
    if running "$pid"; then
      kill -KILL "$pid" 2>/dev/null || true; rc=1
    fi
    local code=0; wait "$pid" || code=$?
    [[ $code == 0 ]] || rc=1
    unset "pid_of[$name]"
  done
  return $rc
}
# Whether process $1 exists and is not a zombie: the state field of /proc/PID/stat, read after
# the command name's closing parenthesis (a name may hold spaces)
running() {
  local stat
  { read -r stat <"/proc/$1/stat"; } 2>/dev/null || return 1
  stat=${stat##*) }
  [[ ${stat%% *} =~ ^[RSDTt]$ ]]
}
# The nodes of the pids file (the supervisor's, respawns included) that are still running,
# into the array nodes_running (builtins only, no subshell: see nap); a pid counts only if it
# is still a node of this run's binaries (the pid of an exited node may have been reused) and
# not a zombie (dead, waiting for its parent to reap it).
running_nodes() {
  nodes_running=()
  [[ -f $output_dir/pids ]] || return 0
  local role pid argv
  while read -r role pid; do
    [[ $role == recorder || $role == viz || -z $pid ]] && continue
    running "$pid" || continue
    { mapfile -d '' -t argv <"/proc/$pid/cmdline"; } 2>/dev/null || continue
    [[ "${argv[*]}" == *"$bin_dir/"* || "${argv[*]}" == *uav_goal_comm* ]] &&
      nodes_running+=("$pid")
  done <"$output_dir/pids"
}
# Whether process $1 exists at all, a zombie included.
exists() {
  [[ -e /proc/$1 ]]
}
# Up to $1 tenths of a second until none of the pids $3... passes the test $2 (running: gone
# or a zombie; exists: not even a zombie left).
await_none() {
  local tenths=$1 test=$2 i; shift 2
  for ((i = 0; i < tenths; i++)); do
    local any=0 pid
    for pid in "$@"; do
      "$test" "$pid" && any=1
    done
    [[ $any == 0 ]] && return 0
    nap
  done
  return 1
}
# Up to $1 tenths of a second until none of the pids $2... is running (or a zombie).
await_gone() {
  local tenths=$1; shift
  await_none "$tenths" running "$@"
}
# The supervisor did not stop its nodes in time: stop them here the way it would have
# (SIGINT, the nodes' orderly stop; SIGKILL after 10 s), so no node outlives run_all.sh.
stop_nodes_here() {
  local left=()
  running_nodes
  left=("${nodes_running[@]}")
  [[ ${#left[@]} -gt 0 ]] || return 0
  stopped_here+=("${left[@]}")
  echo "run_all: stopping node process(es) ${left[*]} here (SIGINT)" >&2
  kill -INT "${left[@]}" 2>/dev/null || true
  await_gone 100 "${left[@]}" && return 0
  echo "run_all: node process(es) still running after 10 s: SIGKILL" >&2
  kill -KILL "${left[@]}" 2>/dev/null || true
  await_gone 100 "${left[@]}" || true
}
stopping='' stopped_here=() nodes_running=()
# A further signal (a second Ctrl-C) during the orderly stop is noted, not obeyed: the
# supervisor and the nodes finish their stop (metrics writes the partial summary)
note_further_signals() {
  trap 'echo "run_all: already stopping (the partial summary is being written)" >&"$err_fd"' \
    INT TERM
}
cleanup() {
  trap - EXIT
  note_further_signals
  local alive=()
  for node in "${!pid_of[@]}"; do  # the simulation first; the observers after it
    [[ $node == recorder || $node == viz ]] && continue
    running "${pid_of[$node]}" && alive+=("${pid_of[$node]}")
  done
  if [[ ${#alive[@]} -gt 0 ]]; then
    kill -INT "${alive[@]}" 2>/dev/null || true
    # the supervisor stops its nodes itself (SIGINT, then SIGKILL after 5 s): up to
    # --stop-timeout s for it and a clean rclpy shutdown of theirs, then the nodes are
    # stopped here, then the supervisor is killed
    if ! await_gone $((stop_timeout_s * 10)) "${alive[@]}"; then
      echo "run_all: the supervisor did not stop within $stop_timeout_s s" >&2
      stop_nodes_here
      kill -KILL "${alive[@]}" 2>/dev/null || true
      wait "${alive[@]}" 2>/dev/null || true
    fi
  fi
  # (nodes the kernel killed with the supervisor, PR_SET_PDEATHSIG, die asynchronously)
  stop_nodes_here
  # and up to 10 s until the nodes stopped here are gone, zombies too (their parent, the
  # supervisor, is gone: the init process reaps them)
  await_none 100 exists "${stopped_here[@]}" || true
  stop_observers 0 10 || true  # the recorder closes a (partial) bag
  wait 2>/dev/null || true
}
# SIGINT (a terminal's Ctrl-C reaches this script, the supervisor, the nodes and the
# observers at once) or SIGTERM: the orderly stop, the partial summary, exit 128 + signal
on_signal() {
  [[ -n $stopping ]] && return
  stopping=$1
  # before the line that says the stop began: a second press that follows that line is
  # noted, never taken by this trap (which returns above) in the gap before cleanup's
  note_further_signals
  echo "run_all: interrupted by SIG$1, stopping the nodes" >&2
  cleanup
  if [[ -f $output_dir/summary.json ]]; then
    "$python" -m uav_goal_comm.graph.summary "$output_dir/summary.json" || true
    echo "run_all: partial results (marked incomplete) in $output_dir" >&2
  else
    echo "run_all: no summary.json in $output_dir" >&2
  fi
  [[ $1 == TERM ]] && exit 143
  exit 130
}
trap 'cleanup >&"$out_fd" 2>&"$err_fd"' EXIT
trap 'on_signal INT >&"$out_fd" 2>&"$err_fd"' INT
trap 'on_signal TERM >&"$out_fd" 2>&"$err_fd"' TERM

echo "run_all: policy $policy, domain $ROS_DOMAIN_ID${namespace:+, namespace /$namespace}," \
     "nodes from $bin_dir, output $output_dir"
if [[ $record == 1 && $observers_here == 0 ]]; then
  echo "run_all: the run is recorded where sim_clock runs"
elif [[ $record == 1 ]]; then  # every publisher waits for it (extra_subscribers: 1)
  [[ -x $bin_dir/recorder ]] || die "node executable $bin_dir/recorder missing: run launch_scripts/setup.sh"
  rec_extra=()
  [[ $viz == 1 ]] && rec_extra=(-p "extra_topics:=['viz/markers:visualization_msgs/msg/MarkerArray']")
  # with respawn an aborted run may be resumed: the recorder goes on until it finishes
  [[ $respawn == 1 ]] && rec_extra+=(-p stop_after_abort:=false)
  "$bin_dir/recorder" "${ros_args[@]}" -p "bag_dir:=$output_dir/bag" "${rec_extra[@]}" \
    >"$output_dir/recorder.log" 2>&1 {nap_fd}<&- {out_fd}>&- {err_fd}>&- &
  pid_of[recorder]=$! recording=1
  echo "recorder ${pid_of[recorder]}" >>"$output_dir/pids"
fi
# viz: an observer, stopped with the recorder; the pose publishers wait for it
if [[ $viz == 1 && $observers_here == 1 ]]; then
  "$bin_dir/viz" "${ros_args[@]}" >"$output_dir/viz.log" 2>&1 {nap_fd}<&- {out_fd}>&- {err_fd}>&- &
  pid_of[viz]=$!
  echo "viz ${pid_of[viz]}" >>"$output_dir/pids"
fi
# The supervisor starts the nodes, respawns them (--respawn) or fails the run at the first
# death the way this script did before (the others get --grace s to stop, then are stopped).
supervise=(--output-dir "$output_dir" --bin-dir "$bin_dir" --grace "$grace_s"
           --nodes "$(IFS=,; echo "${nodes[*]}")" --max-restarts "$max_restarts")
[[ $respawn == 1 ]] || supervise+=(--no-respawn)
[[ $fleet_graph == 1 ]] && supervise+=(--fleet)
"$python" -m uav_goal_comm.runtime.supervisor "${supervise[@]}" -- "${ros_args[@]}" {nap_fd}<&- {out_fd}>&- {err_fd}>&- &
pid_of[supervisor]=$!
# Whether the recorder said it is recording (its log, read with builtins: see nap)
recorder_up() {
  local line
  while IFS= read -r line; do
    [[ $line =~ recording\ .*\ topics ]] && return 0
  done <"$output_dir/recorder.log"
  return 1
}
recorder_seen=0
[[ -n ${pid_of[recorder]:-} ]] || recorder_seen=1
start=$SECONDS
while running "${pid_of[supervisor]}"; do
  [[ $recorder_seen == 0 ]] && recorder_up && recorder_seen=1
  if [[ $recorder_seen == 0 ]] && ! running "${pid_of[recorder]}" &&
     ! recorder_up; then
    echo "run_all: the recorder failed to start; $output_dir/recorder.log:" >&2
    tail -n 15 "$output_dir/recorder.log" >&2
    cleanup
    exit 1
  fi
  if (( timeout_s > 0 && SECONDS - start > timeout_s )); then
    echo "run_all: timeout after $timeout_s s; stopping the nodes" >&2
    cleanup
    exit 1
  fi
  nap
done
rc=0; wait "${pid_of[supervisor]}" || rc=$?
unset "pid_of[supervisor]"
if [[ $rc != 0 ]]; then
  cleanup
  exit 1
fi

if ! has_node metrics; then  # the summary is written where metrics runs
  echo "run_all: ${nodes[*]} finished; the summary is written where metrics runs"
  exit 0
fi
[[ -f $output_dir/summary.json ]] || { echo "run_all: metrics wrote no summary" >&2; exit 1; }
if ! "$python" -c 'import json, sys; sys.exit(json.load(open(sys.argv[1])).get("failed", True))' \
    "$output_dir/summary.json"; then
  echo "run_all: the run is marked failed in $output_dir/summary.json" >&2
  exit 1
fi
grep -h 'finished .* TTIs in' "$output_dir/sim_clock.log" | sed 's/^.*\]: /sim_clock: /' || true
"$python" -m uav_goal_comm.graph.summary "$output_dir/summary.json"
records_file=$output_dir/ttis.jsonl
[[ $record_format == compact ]] && records_file=$output_dir/ttis.bin
echo "run_all: per-TTI records in $records_file"
# every node has exited: stop viz and the recorder, which closes the bag
if ! stop_observers 120 || [[ $recording == 1 && ! -f $output_dir/bag/metadata.yaml ]]; then
  echo "run_all: the recorder or viz did not stop cleanly; see $output_dir/recorder.log," \
       "$output_dir/viz.log" >&2
  exit 1
fi
[[ $recording == 1 ]] && echo "run_all: rosbag2 bag (MCAP) of every topic in $output_dir/bag"
if [[ $plot == 1 ]]; then
  "$python" -m uav_goal_comm.cli plot "$output_dir" --quiet || {
    echo "run_all: plotting failed" >&2; exit 1; }
  echo "run_all: plots in $output_dir/plots"
fi
