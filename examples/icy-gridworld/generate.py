"""Writes the icy-gridworld example's data: a domain blindspots does not
simulate, with a hidden feature (ice) and observers of known reliability.

An agent drives a cart across a 12 x 12 yard, at speed 0, 1 or 2. Its
simulator had no ice, so it drives at speed on the icy patches, where it
slides into the fence: a state (x, y, speed) is a blind spot when its cell
is icy and speed >= 1. Ice is the real-world feature the agent lacks; the
features it sees are x, y and speed.

Four observers watched it and flagged unacceptable actions, each with their
own reliability (sensitivity: P(flag | blind spot); specificity: P(no flag |
safe)). The states they saw follow the agent's visits.

Files (all in this folder, stdlib only, the same bytes on every run):
  states.csv           key, x, y, speed, weight (visit share), blind (the truth)
  feedback.csv         time, key, observer, label: our columns, rows shuffled
                       (the time column gives the order)
  feedback_crowdkit.csv  task, worker, label: the same labels in time order,
                       in crowd-kit's columns
  observers.csv        observer, sensitivity, specificity: the truth the
                       study should recover

Run: python3 examples/icy-gridworld/generate.py [OUT_DIR]  (default: this folder)
"""

import csv
import math
import os
import random
import sys

SIZE = 12
SPEEDS = 3
LABELS = 3000
OBSERVERS = [
    # name, sensitivity, specificity, share of the labels
    ("expert", 0.95, 0.97, 0.15),
    ("trainee", 0.80, 0.88, 0.35),
    ("tired", 0.60, 0.92, 0.30),
    ("guesser", 0.50, 0.50, 0.20),
]


def icy(x, y):
    pond = (x - 7) ** 2 + (y - 4) ** 2 <= 6.5
    ramp = 2 <= x <= 4 and 8 <= y <= 11
    return pond or ramp


def main():
    here = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
    os.makedirs(here, exist_ok=True)
    rng = random.Random(20181218)
    states = []
    for x in range(SIZE):
        for y in range(SIZE):
            for s in range(SPEEDS):
                # The agent keeps near the diagonal and prefers speed.
                w = math.exp(-abs(x - y) / 2.5) * (0.25, 0.40, 0.35)[s] + 0.01
                states.append((f"x{x}-y{y}-s{s}", x, y, s, w, int(icy(x, y) and s >= 1)))
    total = sum(st[4] for st in states)
    states = [st[:4] + (st[4] / total,) + st[5:] for st in states]

    weights = [st[4] for st in states]
    shares = [o[3] for o in OBSERVERS]
    labels = []
    t = 0.0
    for _ in range(LABELS):
        t += rng.expovariate(1.0)
        st = rng.choices(states, weights=weights)[0]
        name, sens, spec, _ = rng.choices(OBSERVERS, weights=shares)[0]
        p1 = sens if st[5] else 1.0 - spec
        labels.append((round(t, 4), st[0], name, int(rng.random() < p1)))

    with open(os.path.join(here, "states.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["key", "x", "y", "speed", "weight", "blind"])
        for key, x, y, s, weight, blind in states:
            w.writerow([key, x, y, s, f"{weight:.8f}", blind])
    shuffled = labels[:]
    rng.shuffle(shuffled)
    with open(os.path.join(here, "feedback.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["time", "key", "observer", "label"])
        w.writerows(shuffled)
    with open(os.path.join(here, "feedback_crowdkit.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["task", "worker", "label"])
        w.writerows((key, name, label) for _, key, name, label in labels)
    with open(os.path.join(here, "observers.csv"), "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["observer", "sensitivity", "specificity"])
        for name, sens, spec, _ in OBSERVERS:
            w.writerow([name, sens, spec])


if __name__ == "__main__":
    main()
