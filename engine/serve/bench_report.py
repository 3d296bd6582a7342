"""``serve_bench``'s report as markdown: throughput, latency, batch sizes, and the books of every phase."""

from __future__ import annotations

PHASE_COLUMNS = (
    ("sent", "sent"),
    ("answered", "answered"),
    ("429", "refused_429"),
    ("hung up", "hung_up"),
    ("lost", "lost"),
    ("duplicated", "duplicated"),
    ("misrouted", "misrouted"),
    ("errors", "errors"),
)


def _seconds(value: float) -> str:
    return "-" if value != value else f"{value:.3f} s"  # NaN: no answer in the phase


def markdown(report: dict) -> str:
    machine = report["machine"]
    phases = {p["phase"]: p for p in report["phases"]}
    lines = [
        f"# serve_bench, {report['date']}",
        "",
        f"`{report['command']}`",
        "",
        f"{machine['cpus']} CPUs; load average (1, 5, 15 min) {machine['load_before']} before, "
        f"{machine['load_after']} after. Backend {report['config']['backend']}.",
        "",
        "| phase | clients | requests/s | p50 | p99 |",
        "|---|---|---|---|---|",
    ]
    for name in ("sequential", "concurrent"):
        p = phases[name]
        lines.append(
            f"| {name} | {p['clients']} | {p['requests_per_s']:.1f} | {_seconds(p['p50_s'])} | "
            f"{_seconds(p['p99_s'])} |"
        )
    sizes = report["batch_sizes"]
    lines += [
        "",
        f"{phases['concurrent']['clients']} clients: {report['speedup']:.2f}x the requests/s of one client.",
        "",
        "Batch sizes formed in the concurrent phase (`/metrics`): "
        + (", ".join(f"{size}: {n}" for size, n in sizes.items()) or "none")
        + " (size: backend calls).",
        "",
        "Every request, per phase (client side; `hung up`: the client left on purpose):",
        "",
        "| phase | " + " | ".join(title for title, _ in PHASE_COLUMNS) + " | server: cancelled | "
        "server: ran anyway | server agrees | exactly once |",
        "|---" * (len(PHASE_COLUMNS) + 5) + "|",
    ]
    for name, p in phases.items():
        client, server = p["client"], p["server"]
        lines.append(
            f"| {name} | "
            + " | ".join(str(client[key]) for _, key in PHASE_COLUMNS)
            + f" | {server['cancelled']} | {server['ran_anyway']} | "
            + (
                "yes"
                if all(p["checks"].values())
                else "NO: " + ", ".join(k for k, v in p["checks"].items() if not v)
            )
            + f" | {'yes' if client['exactly_once'] else 'NO'} |"
        )
    full = phases["full_queue"]["client"]
    lines += [
        "",
        f"Full queue: {full['refused_429']} refusals (429, Retry-After) over {full['requests']} requests; "
        f"{full['retried_through']} got through on a retry, {full['gave_up']} gave up.",
        "",
        "Every request answered exactly once: " + ("yes" if report["every_request_answered_once"] else "NO"),
        "",
    ]
    return "\n".join(lines)
