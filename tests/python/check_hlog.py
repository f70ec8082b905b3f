"""Read an HdrHistogram interval log with the Python `hdrhistogram` package (not our code).

usage: check_hlog.py FILE.hlog

Prints one JSON object: per tag, count, p50, p99 and max in ns (the log's values).
"""

import json
import sys

from hdrh.log import HistogramLogReader
from hdrh.histogram import HdrHistogram


def main() -> int:
    # The bounds of aerograsp's histograms (1 ns .. 60 s, 3 significant digits).
    reference = HdrHistogram(1, 60_000_000_000, 3)
    reader = HistogramLogReader(sys.argv[1], reference)
    out = {}
    while True:
        h = reader.get_next_interval_histogram()
        if h is None:
            break
        out[h.get_tag()] = {
            "count": h.get_total_count(),
            "p50": h.get_value_at_percentile(50.0),
            "p99": h.get_value_at_percentile(99.0),
            "max": h.get_max_value(),
        }
    reader.close()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
