"""Check a recording's Foxglove channels with Foxglove's own SDK, a tool we did not write.

usage: check_foxglove.py FILE.mcap

Every channel whose schema says it is one of Foxglove's well-known messages (`foxglove.NAME`,
which is what makes Foxglove's 3D panel draw it) must hold JSON that Foxglove's Python SDK
(`foxglove-sdk`) builds into that very message: every key a field of the schema and every field there, every
value of the field's type (no boolean for a number), nested messages as the SDK's schema
descriptor says, quaternions of unit norm. The SDK refuses an unknown key or a wrong type; its protobuf encoding of the result is then decoded with Google's
protobuf runtime and compared with the JSON, so nothing was coerced on the way (a float that
became an integer, a frame id that became empty). Prints {"channels": {TOPIC: {"schema",
"messages"}}, "problems": [...]} and exits 1 on a problem.
"""

import json
import math
import sys

import foxglove.messages as fm
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


class Schemas:
    """Foxglove's schema descriptors, as the SDK ships them."""

    def __init__(self):
        self.pool = descriptor_pool.DescriptorPool()
        self.loaded = set()

    def descriptor(self, name):
        """The protobuf descriptor of `foxglove.NAME`."""
        if name not in self.loaded:
            schema = getattr(fm, name.split(".")[-1]).get_schema()
            files = descriptor_pb2.FileDescriptorSet.FromString(bytes(schema.data))
            for f in files.file:
                try:
                    self.pool.Add(f)
                except TypeError:
                    pass  # already added by an earlier schema (a shared dependency)
            self.loaded.add(name)
        return self.pool.FindMessageTypeByName(name)


def repeated(field):
    """Whether a field is a list (protobuf 6 and later spell it `is_repeated`)."""
    if hasattr(field, "is_repeated"):
        return field.is_repeated
    return field.label == field.LABEL_REPEATED


class Refused(Exception):
    """A message this checker refuses before the SDK sees it."""


def build(desc, value, where):
    """The SDK's message for `desc` from the JSON object `value` (the SDK checks names/types).

    Beyond what the SDK refuses: every field of the schema must be there (Foxglove reads a
    missing one as nothing: a transform without a child frame, a quaternion without w), a
    boolean is not a number, and a quaternion must be a rotation (unit norm)."""
    if not isinstance(value, dict):
        raise Refused(f"{where}: {value!r} is not an object ({desc.name})")
    if desc.full_name == "google.protobuf.Timestamp":
        if set(value) != {"sec", "nsec"}:
            raise Refused(f"{where}: a timestamp has keys {sorted(value)}, not sec and nsec")
        return fm.Timestamp(sec=value["sec"], nsec=value["nsec"])
    missing = sorted(set(desc.fields_by_name) - set(value))
    if missing:
        raise Refused(f"{where}: no {', '.join(missing)} ({desc.name})")
    if desc.name == "Quaternion":
        norm = math.sqrt(sum(float(value[k]) ** 2 for k in "xyzw"))
        if abs(norm - 1.0) > 1e-6:
            raise Refused(f"{where}: a quaternion of norm {norm}")
    cls = getattr(fm, desc.name)
    kwargs = {}
    for key, v in value.items():
        field = desc.fields_by_name.get(key)
        if isinstance(v, bool):
            raise Refused(f"{where}.{key}: a boolean, {v}")
        if field is None:
            # Let the SDK say it: an unknown keyword is refused by the constructor.
            kwargs[key] = v
            continue
        if field.message_type is not None:
            if repeated(field):
                if not isinstance(v, list):
                    raise Refused(f"{where}.{key}: {v!r} is not a list")
                kwargs[key] = [
                    build(field.message_type, x, f"{where}.{key}[{i}]") for i, x in enumerate(v)
                ]
            else:
                kwargs[key] = build(field.message_type, v, f"{where}.{key}")
        else:
            kwargs[key] = v
    return cls(**kwargs)


def same(json_value, proto_value, desc, where, problems):
    """Compare the JSON with what the protobuf encoding decodes to."""
    if desc.full_name == "google.protobuf.Timestamp":
        if (proto_value.seconds, proto_value.nanos) != (json_value["sec"], json_value["nsec"]):
            problems.append(f"{where}: timestamp {json_value} became {proto_value}")
        return
    for key, v in json_value.items():
        field = desc.fields_by_name[key]
        got = getattr(proto_value, key)
        if field.message_type is not None:
            if repeated(field):
                if len(got) != len(v):
                    problems.append(f"{where}.{key}: {len(v)} items became {len(got)}")
                    continue
                for i, (a, b) in enumerate(zip(v, got)):
                    same(a, b, field.message_type, f"{where}.{key}[{i}]", problems)
            else:
                same(v, got, field.message_type, f"{where}.{key}", problems)
        elif isinstance(v, float):
            if not (got == v or (math.isnan(v) and math.isnan(got))):
                problems.append(f"{where}.{key}: {v!r} became {got!r}")
        elif got != v:
            problems.append(f"{where}.{key}: {v!r} became {got!r}")


def main() -> int:
    schemas = Schemas()
    channels, problems = {}, []
    with open(sys.argv[1], "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not schema.name.startswith("foxglove."):
                continue
            entry = channels.setdefault(channel.topic, {"schema": schema.name, "messages": 0})
            entry["messages"] += 1
            where = f"{channel.topic}@{message.log_time}"
            if channel.message_encoding != "json":
                problems.append(f"{where}: encoding {channel.message_encoding}")
                continue
            try:
                desc = schemas.descriptor(schema.name)
            except (AttributeError, KeyError) as e:
                problems.append(f"{where}: Foxglove has no schema {schema.name} ({e})")
                continue
            value = json.loads(message.data)
            try:
                encoded = build(desc, value, where).encode()
            except Refused as e:
                problems.append(str(e))
                continue
            except (TypeError, ValueError, KeyError, OverflowError) as e:
                problems.append(f"{where}: the SDK refuses it: {e}")
                continue
            decoded = message_factory.GetMessageClass(desc).FromString(bytes(encoded))
            same(value, decoded, desc, where, problems)
            if len(problems) > 20:
                break
    if not channels:
        problems.append("no channel in a foxglove.* schema")
    print(json.dumps({"channels": channels, "problems": problems[:20]}))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
