"""``python -m topobench.suites``: rebuild the shipped suite files from their recipes."""

from . import write_suites

if __name__ == "__main__":
    man = write_suites()
    for name, e in man["suites"].items():
        print(f"{name:16s} {e['worlds']:4d} {e['sha256'][:16]}")
