"""Assemble bench/RESULTS.md: a short header (machine, date, versions) and every
bench/results/*.md section in a fixed order (solver_table.md, scaling.md, numpy_assembly.md, peer.md, then any
others alphabetically), with the scaling plot embedded.

    PYTHONPATH=python python3 bench/make_results.py
"""
from __future__ import annotations

import glob
import os
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
ORDER = ["solver_table.md", "scaling.md", "numpy_assembly.md", "peer.md"]
PLOT = "scaling.png"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform
    return platform.processor() or "unknown"


def _nproc() -> str:
    try:
        return str(len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return str(os.cpu_count())


def _version(module: str) -> str:
    try:
        from importlib.metadata import version
        return version(module)
    except Exception:
        pass
    try:
        mod = __import__(module)
        return str(getattr(mod, "__version__", "?"))
    except Exception as exc:  # not installed
        return f"not importable ({type(exc).__name__})"


def _flexdlcc_version() -> str:
    try:
        import flexdlcc
        return f"{flexdlcc.__version__} (from {os.path.dirname(flexdlcc.__file__)})"
    except Exception as exc:
        return f"not importable ({type(exc).__name__}: {exc})"


def header() -> str:
    import platform
    mem = "?"
    try:
        with open("/proc/meminfo") as f:
            kb = int(f.readline().split()[1])
            mem = f"{kb / 2 ** 20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    return "\n".join([
        "# flexdlcc benchmark results",
        "",
        f"Assembled by `bench/make_results.py` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} from "
        "`bench/results/*.md`; each section says which script generated it and when.",
        "",
        f"- machine: `nproc` = {_nproc()}, CPU {_cpu_model()}, memory {mem}, {platform.system()} {platform.release()}",
        f"- Python {platform.python_version()}; flexdlcc {_flexdlcc_version()}; numpy {_version('numpy')}; "
        f"highspy {_version('highspy')}",
        "",
    ])


def sections() -> list[str]:
    files = sorted(glob.glob(os.path.join(RESULTS, "*.md")))
    names = [os.path.basename(f) for f in files]
    ordered = [n for n in ORDER if n in names] + sorted(n for n in names if n not in ORDER)
    return ordered


def main() -> str:
    parts = [header()]
    for name in sections():
        with open(os.path.join(RESULTS, name)) as f:
            # links relative to bench/results/ ("../x.png") are relative to bench/ here
            text = f.read().rstrip().replace("](../", "](") + "\n"
        parts.append(text)
        if name == "scaling.md" and os.path.exists(os.path.join(HERE, PLOT)):
            parts.append(f"![Scaling with the number of set points (log-log)]({PLOT})\n")
    out = "\n".join(parts)
    path = os.path.join(HERE, "RESULTS.md")
    with open(path, "w") as f:
        f.write(out)
    print(f"wrote {path} ({', '.join(sections()) or 'no sections'})")
    return out


if __name__ == "__main__":
    main()
