"""Every topic the run trusts is guarded (issue 19 item 2): the ledgers on diagnostics.

A forger publishes ledgers on diagnostics under a real role's name (``channel``; a rejected
count of 777, the symptom the issue saw summed into a clean run) once metrics and the
recorder matched its writer; it stays in the graph, as ``ros2 topic pub -r`` does:

* not tolerated: the clock names it as an intruder on diagnostics and aborts the run (or
  refuses to start it);
* tolerated (``--tolerate``, as a test's fuzzer is): metrics still refuses every forged
  ledger by its writer (the ledger's number is not the writer's publication number), never
  sums it, names the publishers, and the run fails for it -- not for the emulation. The run
  is held (the target's hold_at_tti) until metrics' own log shows it refused all of them:
  a writer's acknowledgement does not wait for a late reader, and Fast DDS acknowledges a
  sample only at its next heartbeat (3 s), so a free run could end before the last one came.

And a stray publisher on a recorded topic does not keep the recorder from closing its bag
(that run held until the recorder acknowledged one of the stray's messages, then released).
"""

import json
import os
from pathlib import Path
import subprocess
import sys

from held_runs import held_params
from held_runs import release
from held_runs import wait_for
from held_runs import wait_for_text
import procs
import pytest

from uav_goal_comm.graph import verdicts

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
#: the forged-ledger runs: two episodes (40 TTIs), held before HOLD_AT_TTI, so that each is
#: still going when the forger's ledgers come and when the clock's graph check looks (a
#: held run, not a long one)
EPISODES = 2
#: forged ledgers published (metrics logs the first ten it refuses, one line each)
FORGED = 5
#: metrics' log line for each of them
REFUSED = 'refused forged a ledger for channel'
#: the runs are held before this TTI: the tolerated one while metrics takes the forged
#: ledgers (then released), the other until the clock's graph check aborts it
HOLD_AT_TTI = 30

#: a forger: ``count`` messages once ``readers`` readers matched its writer (with a
#: ``period_s``: each once the previous one is acknowledged, one per ``period_s`` at most;
#: without: back to back, from the writer's history of 100); then it stays until killed
FORGER = '''
import sys
import time
import rclpy
from rclpy.duration import Duration
from uav_goal_comm.graph import accounting
from uav_goal_comm.nodes import messages
topic, type_name, readers, count = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
period_s = float(sys.argv[5])
rclpy.init()
node = rclpy.create_node('forger')
from diagnostic_msgs.msg import DiagnosticArray as Type
if type_name == 'ledger':
    values = {'channel/command.rejected': 777, 'channel/command.accepted': 1,
              'uav/pose.sent': 30001, accounting.SEQ_KEY: 7}
    msg = messages.diagnostic_array(0, 'channel: ' + accounting.STATUS_NAME, '777 rejected',
                                    values, hardware_id='channel')
else:
    msg = Type()
pub = node.create_publisher(Type, topic, messages.OBSERVER_QOS)
while pub.get_subscription_count() < readers:
    rclpy.spin_once(node, timeout_sec=0.05)
for i in range(count):
    pub.publish(msg)
    said = ''
    if period_s:  # one at a time, each once acknowledged (a stream for as long as it runs)
        acked = pub.wait_for_all_acked(Duration(seconds=10))
        said = ', acknowledged' if acked else ', not acknowledged within 10 s'
        time.sleep(period_s)  # (pacing, nothing waits on it)
    print(f'forger: published {i + 1}{said}', flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
'''


def _forger(env, log, topic, kind, readers, count, period_s=0.0):
    return procs.start([sys.executable, '-c', FORGER, topic, kind, str(readers), str(count),
                        str(period_s)], env=env, stdout=log, stderr=subprocess.STDOUT)


def _run_all(domain_id, out, *extra):
    return procs.start(
        ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id', str(domain_id),
         '--output-dir', str(out), '--episodes', str(EPISODES), '--timeout', '300',
         '--no-plot', *extra] + [a for o in OVERRIDES for a in ('--set', o)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.parametrize('tolerated', [False, True])
def test_a_forged_ledger_is_named_and_never_summed(tmp_path, ros_domain_id, tolerated):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    out = tmp_path / 'run'
    with open(tmp_path / 'forger.log', 'w') as log:
        # its readers: metrics and the recorder (both subscribe to diagnostics); back to
        # back: they may all come before metrics' graph knows the forger's node name (seen
        # once under load: every refusal named only '_NODE_NAME_UNKNOWN_' publishers), and
        # metrics then asks again for the names when it writes the summary
        forger = _forger(env, log, 'diagnostics', 'ledger', 2, FORGED)
    run = None
    try:
        held = ('--params', str(held_params(out, HOLD_AT_TTI)))
        if tolerated:  # held until metrics has refused every forged ledger, then let go
            run = _run_all(ros_domain_id, out, '--tolerate', 'forger', *held)
            metrics_log = out / 'metrics.log'
            assert wait_for(lambda: metrics_log.exists() and metrics_log.read_text(
                errors='replace').count(REFUSED) >= FORGED, run,
                f'{FORGED} x {REFUSED!r} in {metrics_log}'), 'the run ended while held'
            release(ros_domain_id)
        else:  # held until the clock refuses or aborts it (never released)
            run = _run_all(ros_domain_id, out, *held)
        stdout, _ = procs.finish(run, 300, 'run_all.sh')
    finally:
        procs.cleanup(run, forger)
    assert run.returncode == 1, stdout
    forged = (tmp_path / 'forger.log').read_text()
    if not tolerated:  # the clock: an intruder on diagnostics, named
        clock = [v for v in verdicts.read(out / verdicts.VERDICTS_FILE)
                 if v['role'] == 'sim_clock' and v['kind'] == 'aborted']
        assert clock and "node 'forger'" in clock[-1]['reason'], (clock, stdout)
        assert '/diagnostics' in clock[-1]['reason'], clock
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] is True
    failure = '; '.join(summary['failure'])
    assert 'lost inside the emulation' not in failure, failure
    if tolerated:  # let through the graph check, refused by metrics per message
        assert f'forger: published {FORGED}' in forged, forged
        assert 'forged ledger(s) on diagnostics refused' in failure, failure
        assert 'a ledger for channel: ledger.seq 7 came as publication' in failure, failure
        assert '/forger' in failure, failure  # the publishers named
        assert summary['accounting']['metrics']['received']['diagnostics']['foreign'] == FORGED
        assert f'{FORGED} forged ledger(s) on diagnostics refused' in failure, failure
    # never summed: the forged counts are nowhere in the ledgers metrics kept
    channel = summary['accounting'].get('channel', {'received': {}, 'sent': {}})
    assert channel['received'].get('channel_command', {}).get('rejected', 0) != 777
    assert all(ledger['sent'].get('uav_pose', 0) != 30001
               for ledger in summary['accounting'].values())
    assert 'Traceback' not in (out / 'recorder.log').read_text()


def test_a_stray_publisher_does_not_keep_the_recorder_waiting(tmp_path, ros_domain_id):
    """metrics/episode is recorded and not guarded (nothing reads it): a stray publisher
    there keeps sending after the run; the recorder closes its bag anyway and names it.

    The run is held until the recorder acknowledged one of the stray's messages (its reader
    matched the stray's writer, so its graph has the stray): a free run of 100 TTIs could
    end before the stray's process is even up (rehearsal 82: the stray's log was empty)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    out = tmp_path / 'run'
    stray_log = tmp_path / 'stray.log'
    with open(stray_log, 'w') as log:
        # a message every time the last is acknowledged, for as long as it runs
        stray = _forger(env, log, 'metrics/episode', 'empty', 1, 10 ** 9, 0.01)
    run = None
    try:
        run = _run_all(ros_domain_id, out, '--episodes', '5',
                       '--params', str(held_params(out, HOLD_AT_TTI)))
        assert wait_for_text(stray_log, ', acknowledged\n', run), \
            'the run ended while held, before the recorder acknowledged a stray message'
        release(ros_domain_id)
        stdout, _ = procs.finish(run, 300, 'run_all.sh')
    finally:
        procs.cleanup(run, stray)
    assert run.returncode == 0, stdout
    recorder = (out / 'recorder.log').read_text()
    assert 'still publishing, not of the run (not waited for): /forger on ' \
        '/metrics/episode' in recorder, recorder + stray_log.read_text()[-500:]
    assert (out / 'bag' / 'metadata.yaml').exists() and 'Traceback' not in recorder
