"""The proactive repetition scheme (Section II-C), independent of how SNRs were drawn.

Repetition j (1-based) of a TTI's command starts at (j - 1) T_rep after the TTI start and,
if decodable, is decoded t^Tr_j later. The UAV takes the first repetition decoded in time
and ignores the rest. The ACK is assumed instantaneous (ideal uplink), so a repetition is
sent only if it starts before the command has been decoded; repetitions already in flight
then still count as sent. A repetition that would finish after the TTI ends is lost: the
next TTI's command supersedes it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class RepetitionOutcome(NamedTuple):
    decoded: np.ndarray        #: (B,) bool, the command reached the UAV in this TTI
    decode_time_s: np.ndarray  #: (B,) decode time after the TTI start; +inf if not decoded
    sent: np.ndarray           #: (B, K_cap) bool, repetition j was transmitted
    ack: np.ndarray            #: (B, K_cap) bool, ACK (True) or NACK (False) where sent
    transmissions: np.ndarray  #: (B,) int, number of repetitions sent


def resolve_repetitions(decodable: np.ndarray, t_tr_s: np.ndarray, k_max: np.ndarray,
                        repetition_interval_s: float, tti_s: float,
                        repetition_major: bool = False) -> RepetitionOutcome:
    """Resolve one TTI of proactive repetition.

    Args:
      decodable: (B, K_cap) bool, SNR of repetition j exceeds the threshold (Eq. 6).
      t_tr_s: (B, K_cap) transmission delay of repetition j (Eq. 5), seconds.
      k_max: (B,) int, maximum repetition number of each episode's command, 1..K_cap.
      repetition_interval_s: T_rep.
      tti_s: T.
      repetition_major: the two arrays are given as (K_cap, B) instead (faster); the
        outputs are (B, K_cap) either way.
    """
    if not repetition_major:
        decodable, t_tr_s = decodable.T, t_tr_s.T
    k_cap = decodable.shape[0]
    k_max = np.asarray(k_max)
    start_s = (np.arange(k_cap, dtype=np.float64) * repetition_interval_s)[:, None]
    finish_s = start_s + t_tr_s                                          # (K_cap, B)
    allowed = np.arange(1, k_cap + 1)[:, None] <= k_max[None, :]
    in_time = decodable & allowed & (finish_s <= tti_s)
    decode_time = np.min(np.where(in_time, finish_s, np.inf), axis=0)
    decoded = np.isfinite(decode_time)
    sent = allowed & (start_s < decode_time[None, :])
    ack = sent & in_time
    return RepetitionOutcome(decoded, decode_time, sent.T, ack.T, np.sum(sent, axis=0))
