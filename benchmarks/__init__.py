"""Speed and memory targets, run by ``make bench``; ratios are measured side by side in one run."""
