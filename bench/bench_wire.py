"""zenoh on loopback: messages per second and one-way latency (median, p99) of Samples from a
RunPublisher to a subscriber in another process, for 4 and 200 modes; the recorder's
writing throughput; and the validator's protobuf path for blocks of Samples.

Baselines, measured in the same run: a ``multiprocessing`` pipe between the same two
processes carrying the same bytes (the operating system's IPC without middleware), and for
the recording a plain file write of the same bytes, for the protobuf path ``accept`` of the
same payloads one by one. Latency is ``perf_counter`` at arrival
minus the ``perf_counter`` the sender put into ``Sample.time`` (one clock on one machine).
Throughput: ``N_BURST`` messages as fast as the publisher can put them (lossless: BLOCK);
latency: ``N_PACED`` messages one every ``PACE`` seconds, so no queue builds up.
"""

from __future__ import annotations

import multiprocessing
import tempfile
import time
from pathlib import Path

import numpy as np
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import StreamValidator, encode_samples
from flutterscope.wire.keys import run_key

from tests.sample_layouts import time_first

N_BURST = 20_000
N_PACED = 2_000
PACE = 0.0005  # [s]
RUN_ID = "bench"


def payloads(n_modes: int, count: int) -> list[bytes]:
    rng = np.random.default_rng(0)
    vectors = tuple(rng.standard_normal((count, n_modes)) for _ in range(5))
    return encode_samples(1, np.ones(count), vectors)


def bench_info(n_modes: int) -> pb.RunInfo:
    """The benches' RunInfo of ``n_modes`` modes (identity mass and stiffness, dt 1 s)."""
    return pb.RunInfo(run_id=RUN_ID, modes=[f"m{i}" for i in range(n_modes)], dt=1.0,
                      mass=np.eye(n_modes).ravel(), damping=np.zeros(n_modes**2),
                      stiffness=np.eye(n_modes).ravel())


def stamped(payload: bytes) -> bytes:
    """The payload with ``time`` replaced by the send instant (perf_counter)."""
    sample = pb.Sample.FromString(payload)
    sample.time = time.perf_counter()
    return sample.SerializeToString()


def _receive_zenoh(port: int, count: int, results) -> None:
    import zenoh
    from flutterscope.wire.session import open_session

    with open_session(role="client", port=port) as session:
        subscriber = session.declare_subscriber(
            run_key(RUN_ID, "sample"), zenoh.handlers.FifoChannel(100_000)
        )
        results.put("ready")
        for phase in ("burst", "paced"):
            n = count if phase == "burst" else N_PACED
            latency = np.empty(n)
            for index in range(n):
                data = subscriber.recv().payload.to_bytes()
                latency[index] = time.perf_counter() - pb.Sample.FromString(data).time
                if index == 0:
                    first = time.perf_counter()
            results.put((phase, n / (time.perf_counter() - first) if n > 1 else 0.0, latency))
        subscriber.undeclare()


def _receive_pipe(connection, count: int, results) -> None:
    for phase in ("burst", "paced"):
        n = count if phase == "burst" else N_PACED
        latency = np.empty(n)
        for index in range(n):
            data = connection.recv_bytes()
            latency[index] = time.perf_counter() - pb.Sample.FromString(data).time
            if index == 0:
                first = time.perf_counter()
        results.put((phase, n / (time.perf_counter() - first), latency))


def _send_all(send, messages: list[bytes]) -> None:
    for message in messages:
        send(stamped(message))
    time.sleep(0.3)  # let the burst drain before the paced phase
    for message in messages[:N_PACED]:
        send(stamped(message))
        deadline = time.perf_counter() + PACE
        while time.perf_counter() < deadline:
            pass


def measure_zenoh(n_modes: int) -> dict:
    from flutterscope.adapters.publisher import RunPublisher
    from flutterscope.wire.session import free_port, open_session

    context = multiprocessing.get_context("spawn")  # zenoh is not fork-safe
    results = context.Queue()
    port = free_port()
    messages = payloads(n_modes, N_BURST)
    info = bench_info(n_modes)
    with open_session(role="router", port=port) as session:
        receiver = context.Process(target=_receive_zenoh, args=(port, N_BURST, results))
        receiver.start()
        assert results.get(timeout=30) == "ready"
        with RunPublisher(info, session=session, wait_for_subscriber=10) as run:
            _send_all(run.publish_encoded, messages)
            outcome = {
                phase: (rate, latency)
                for phase, rate, latency in (results.get(timeout=120) for _ in range(2))
            }
        receiver.join(timeout=30)
    return outcome


def measure_pipe(n_modes: int) -> dict:
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    receiving, sending = context.Pipe(duplex=False)
    receiver = context.Process(target=_receive_pipe, args=(receiving, N_BURST, results))
    receiver.start()
    _send_all(sending.send_bytes, payloads(n_modes, N_BURST))
    outcome = {
        phase: (rate, latency)
        for phase, rate, latency in (results.get(timeout=120) for _ in range(2))
    }
    receiver.join(timeout=30)
    return outcome


def measure_recording(n_modes: int) -> tuple[float, float, float]:
    """(messages/s RecordingWriter.write, messages/s write_many, messages/s plain file)."""
    from flutterscope.files.recording import RecordingWriter

    messages = payloads(n_modes, N_BURST)
    topic = run_key(RUN_ID, "sample")
    rates = []
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"
        started = time.perf_counter()
        with RecordingWriter(path) as writer:
            for index, message in enumerate(messages):
                writer.write(topic, message, index)
        rates.append(N_BURST / (time.perf_counter() - started))
        started = time.perf_counter()
        with RecordingWriter(path) as writer:
            writer.write_many(topic, messages, list(range(N_BURST)))
        rates.append(N_BURST / (time.perf_counter() - started))
        started = time.perf_counter()
        with open(Path(folder) / "plain.bin", "wb") as stream:
            for message in messages:
                stream.write(message)
        rates.append(N_BURST / (time.perf_counter() - started))
    return tuple(rates)


def protobuf_path_cost(n_modes: int, block_size: int, n_samples: int = 4_000,
                       rounds: int = 5) -> tuple[float, float]:
    """CPU time [us a sample] (``time.process_time``, best of ``rounds``) of
    ``StreamValidator.accept_samples`` on ``n_samples`` Samples not in the canonical layout
    (``tests.sample_layouts.time_first``: protobuf parses them), in blocks of
    ``block_size``, and of ``StreamValidator.accept`` on each of them (the baseline)."""
    reordered = [time_first(pb.Sample.FromString(payload))
                 for payload in payloads(n_modes, n_samples)]
    info = bench_info(n_modes).SerializeToString()
    key = run_key(RUN_ID, "sample")

    def in_blocks(validator: StreamValidator) -> None:
        for start in range(0, n_samples, block_size):
            validator.accept_samples(RUN_ID, reordered[start:start + block_size])

    def one_by_one(validator: StreamValidator) -> None:
        for payload in reordered:
            validator.accept(key, payload)

    costs = {in_blocks: [], one_by_one: []}
    for _ in range(rounds):
        for validate, spent in costs.items():
            validator = StreamValidator(identification=True)
            validator.accept(run_key(RUN_ID, "info"), info)
            started = time.process_time()
            validate(validator)
            spent.append((time.process_time() - started) / n_samples * 1e6)
            assert validator.n_accepted == 1 + n_samples and not validator.rejections
    return min(costs[in_blocks]), min(costs[one_by_one])


def main() -> None:
    print(
        "| modes | payload [B] | zenoh [msg/s] | pipe [msg/s] | zenoh / pipe | zenoh latency "
        "median / p99 [us] | pipe latency median / p99 [us] |"
    )
    print("|---|---|---|---|---|---|---|")
    for n_modes in (4, 200):
        zenoh_result, pipe_result = measure_zenoh(n_modes), measure_pipe(n_modes)
        size = len(payloads(n_modes, 1)[0])
        z_rate, p_rate = zenoh_result["burst"][0], pipe_result["burst"][0]
        z_lat, p_lat = (
            1e6 * np.percentile(r["paced"][1], [50, 99]) for r in (zenoh_result, pipe_result)
        )
        print(
            f"| {n_modes} | {size} | {z_rate:,.0f} | {p_rate:,.0f} | {z_rate / p_rate:.2f} | "
            f"{z_lat[0]:.0f} / {z_lat[1]:.0f} | {p_lat[0]:.0f} / {p_lat[1]:.0f} |"
        )
    print()
    print(
        "| modes | payload [B] | RecordingWriter.write [msg/s] | write_many [msg/s] | "
        "write_many [MB/s] | plain file [msg/s] | plain file [MB/s] | write_many / plain |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for n_modes in (4, 10, 200):  # 10: the 10-mode simulation writing MCAP (bench_sim)
        single, many, plain = measure_recording(n_modes)
        size = len(payloads(n_modes, 1)[0])
        print(f"| {n_modes} | {size} | {single:,.0f} | {many:,.0f} | {many * size / 1e6:.1f} | "
              f"{plain:,.0f} | {plain * size / 1e6:.1f} | {many / plain:.3f} |")
    print()
    print("| modes | block of | accept_samples, protobuf path [us a sample] | "
          "accept one by one [us a sample] | accept_samples / accept |")
    print("|---|---|---|---|---|")
    for block_size in (1, 2, 100, 2_000):
        in_blocks, one_by_one = protobuf_path_cost(4, block_size)
        print(f"| 4 | {block_size:,} | {in_blocks:.2f} | {one_by_one:.2f} | "
              f"{in_blocks / one_by_one:.2f} |")


if __name__ == "__main__":
    main()
