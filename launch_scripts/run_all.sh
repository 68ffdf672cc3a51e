#!/usr/bin/env bash
# Run the whole ROS 2 simulation: every node (sim_clock, bs_agent, channel, uav, target,
# metrics) as its own process with the params file, wait for the metrics summary, print it.
# Every process started here is stopped on exit, error or Ctrl-C; the exit code is non-zero
# if any node failed. A node that dies is respawned (uav_goal_comm/nodes/supervisor.py): the
# graph restarts and resumes at the last whole episode, with the same records.
#
# usage: launch_scripts/run_all.sh [options] [name:=value ...]
#   --policy NAME       p_controller (default) | dqn | velocity_oracle   (or policy:=NAME)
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
#                       summary) before stopping them (default 20)
#   --nodes LIST        start only these nodes, comma-separated (default: all six); the
#                       others run elsewhere, e.g. another host on the same domain id:
#                       --nodes sim_clock,bs_agent,metrics here, --nodes channel,uav,target
#                       there (see docs/ros_graph.md, "Two hosts")
#   --no-record         do not record the run (default: a rosbag2 bag, metadata.yaml + MCAP,
#                       of every topic in <output dir>/bag, by the recorder node; with
#                       --nodes, the graph's one recorder runs where sim_clock runs)
#   --no-plot           do not draw the run's PNGs (default: uav-goal-comm plot <output dir>)
#   --viz               also start the viz node: visualization_msgs/MarkerArray on viz/markers
#                       (BS, UAV, target, d_th circle) for RViz / Foxglove, recorded too
#                       (with --nodes: where sim_clock runs)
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

policy=p_controller checkpoint='' episodes='' seed='' namespace='' executor='' subset=''
domain_id=${ROS_DOMAIN_ID:-0} timeout_s=0 output_dir='' grace_s=20 record=1 plot=1 viz=0
wait_subscribers=0 respawn='' max_restarts=3
params=$root/config/ros_params.yaml
[[ -f $params ]] || params=$root/share/uav_goal_comm/config/ros_params.yaml
overrides=() tolerated=()

die() { echo "run_all: $*" >&2; exit 2; }
need() { [[ $# -ge 2 && -n $2 ]] || die "option $1 needs a value"; }
while [[ $# -gt 0 ]]; do
  case $1 in
    --policy) need "$@"; policy=$2; shift 2 ;;
    --checkpoint) need "$@"; checkpoint=$2; shift 2 ;;
    --episodes) need "$@"; episodes=$2; shift 2 ;;
    --seed) need "$@"; seed=$2; shift 2 ;;
    --set) need "$@"; overrides+=("$2"); shift 2 ;;
    --namespace) need "$@"; namespace=${2#/}; shift 2 ;;
    --domain-id) need "$@"; domain_id=$2; shift 2 ;;
    --params) need "$@"; params=$2; shift 2 ;;
    --output-dir) need "$@"; output_dir=$2; shift 2 ;;
    --executor) need "$@"; executor=$2; shift 2 ;;
    --timeout) need "$@"; timeout_s=$2; shift 2 ;;
    --grace) need "$@"; grace_s=$2; shift 2 ;;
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
    policy:=*) policy=${1#*:=}; shift ;;
    checkpoint:=*) checkpoint=${1#*:=}; shift ;;
    episodes:=*) episodes=${1#*:=}; shift ;;
    seed:=*) seed=${1#*:=}; shift ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done

[[ $episodes == '' || $episodes =~ ^[1-9][0-9]*$ ]] || die "--episodes must be a positive integer, got '$episodes'"
[[ $seed == '' || $seed =~ ^[0-9]+$ ]] || die "--seed must be a non-negative integer, got '$seed'"
[[ $domain_id =~ ^[0-9]+$ ]] && (( domain_id <= 232 )) || die "--domain-id must be 0..232, got '$domain_id'"
[[ $timeout_s =~ ^[0-9]+$ ]] || die "--timeout must be whole seconds, got '$timeout_s'"
[[ $grace_s =~ ^[0-9]+$ ]] || die "--grace must be whole seconds, got '$grace_s'"
[[ $max_restarts =~ ^[0-9]+$ ]] || die "--max-restarts must be a non-negative integer, got '$max_restarts'"
[[ $wait_subscribers =~ ^[0-9]+$ ]] && (( wait_subscribers <= 15 )) || die "--wait-subscribers must be 0..15, got '$wait_subscribers'"
[[ -f $params ]] || die "params file not found: $params"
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
rm -f "$output_dir/summary.json" "$output_dir/pids" "$output_dir/ttis.jsonl"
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
  echo '/**/bs_agent:'
  echo '  ros__parameters:'
  echo "    policy: $(q "$policy")"
  [[ -n $checkpoint ]] && echo "    checkpoint: $(q "$checkpoint")"
  echo '/**/metrics:'
  echo '  ros__parameters:'
  echo "    output_dir: $(q "$output_dir")"
  echo "    run_label: $(q "$policy")"
} >"$run_params"

ros_args=(--ros-args --params-file "$params" --params-file "$run_params")
if [[ -n $namespace ]]; then
  ros_args+=(-r "__ns:=/$namespace" -r "/clock:=/$namespace/clock")
fi

declare -A pid_of=()
# Stop the observers: viz at once, the recorder after up to $1 s in which it drains its queue
# and exits by itself (it closes the bag once the run is over and its topics are quiet);
# with SIGTERM: rclpy handles it, and unlike SIGINT it is not ignored by background jobs of
# a non-interactive shell; SIGKILL after $2 s (default 30). Returns non-zero if one did not
# stop cleanly.
stop_observers() {
  local rc=0 name drain_s=${1:-0} term_s=${2:-30}
  for name in viz recorder; do
    local pid=${pid_of[$name]:-}
    [[ -n $pid ]] && kill -0 "$pid" 2>/dev/null || continue
    if [[ $name == recorder ]]; then
      for _ in $(seq $((drain_s * 10))); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq $((term_s * 10))); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then
      kill -KILL "$pid" 2>/dev/null || true; rc=1
    fi
    local code=0; wait "$pid" || code=$?
    [[ $code == 0 ]] || rc=1
    unset "pid_of[$name]"
  done
  return $rc
}
cleanup() {
  trap - EXIT INT TERM
  local alive=()
  for node in "${!pid_of[@]}"; do  # the simulation first; the observers after it
    [[ $node == recorder || $node == viz ]] && continue
    kill -0 "${pid_of[$node]}" 2>/dev/null && alive+=("${pid_of[$node]}")
  done
  if [[ ${#alive[@]} -gt 0 ]]; then
    kill -INT "${alive[@]}" 2>/dev/null || true
    for _ in $(seq 50); do  # up to 5 s for a clean rclpy shutdown, then force
      local any=0
      for pid in "${alive[@]}"; do kill -0 "$pid" 2>/dev/null && any=1; done
      [[ $any == 0 ]] && break
      sleep 0.1
    done
    kill -KILL "${alive[@]}" 2>/dev/null || true
  fi
  stop_observers 0 10 || true  # the recorder closes a (partial) bag
  wait 2>/dev/null || true
}
on_signal() { echo "run_all: interrupted, stopping the nodes" >&2; cleanup; exit 130; }
trap cleanup EXIT
trap on_signal INT TERM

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
    >"$output_dir/recorder.log" 2>&1 &
  pid_of[recorder]=$! recording=1
  echo "recorder ${pid_of[recorder]}" >>"$output_dir/pids"
fi
# viz: an observer, stopped with the recorder; the pose publishers wait for it
if [[ $viz == 1 && $observers_here == 1 ]]; then
  "$bin_dir/viz" "${ros_args[@]}" >"$output_dir/viz.log" 2>&1 &
  pid_of[viz]=$!
  echo "viz ${pid_of[viz]}" >>"$output_dir/pids"
fi
# The supervisor starts the nodes, respawns them (--respawn) or fails the run at the first
# death the way this script did before (the others get --grace s to stop, then are stopped).
supervise=(--output-dir "$output_dir" --bin-dir "$bin_dir" --grace "$grace_s"
           --nodes "$(IFS=,; echo "${nodes[*]}")" --max-restarts "$max_restarts")
[[ $respawn == 1 ]] || supervise+=(--no-respawn)
"$python" -m uav_goal_comm.nodes.supervisor "${supervise[@]}" -- "${ros_args[@]}" &
pid_of[supervisor]=$!
start=$SECONDS
while kill -0 "${pid_of[supervisor]}" 2>/dev/null; do
  if [[ -n ${pid_of[recorder]:-} ]] && ! grep -q 'recording .* topics' "$output_dir/recorder.log" &&
     ! kill -0 "${pid_of[recorder]}" 2>/dev/null; then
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
  sleep 0.1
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
"$python" -m uav_goal_comm.nodes.summary "$output_dir/summary.json"
echo "run_all: per-TTI records in $output_dir/ttis.jsonl"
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
