"""A reader that shares no code with driftlab: the plain ``mcap`` library, and protobuf
classes built from the file's own FileDescriptorSet. Tests read recordings with it to check
the project against a third party."""

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def read_with_plain_mcap(path):
    """Decode every message with protobuf from the file's own FileDescriptorSet."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        (schema,) = summary.schemas.values()
        descriptors = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        pool = descriptor_pool.DescriptorPool()
        for file in descriptors.file:
            pool.Add(file)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
        names = [f.name for f in cls.DESCRIPTOR.fields]
        (channel,) = summary.channels.values()
        rows, log_times = [], []
        for _, _, message in reader.iter_messages():
            decoded = cls.FromString(message.data)
            rows.append([getattr(decoded, n) for n in names])
            log_times.append(message.log_time)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        return summary, channel, names, np.array(rows), np.array(log_times), metadata


def pendulum_position_residual_max(path) -> float:
    """max |x² + y² − l²| over a pendulum recording, read with the plain reader: what a
    check of driftlab's measured residual is compared against."""
    _, _, names, rows, _, metadata = read_with_plain_mcap(path)
    x, y = rows[:, names.index("x")], rows[:, names.index("y")]
    return float(np.max(np.abs(x**2 + y**2 - float(metadata["run"]["parameter.length"]) ** 2)))
