"""A run's identity, in one versioned schema, and the one migration that reads older records.

A run's identity (`dagger.RunSpec.identity`) is what its results depend on; its folder refuses a
run of any other. From schema 2 on it records every setting as the run used it: the rule's
class, every hyperparameter and any other plain public attribute of the rule (a subclass's own
settings), the novice's settings as decided for the task (the input dropout for the
observation's size, the loss for the action space). Schema 1 (records without a "schema" key)
left out the settings in `ADDED` where they held the value that left runs as they were before
the setting existed, recorded the rule's class only for a class other than the registered one,
no attributes beyond the hyperparameters, the class of an expert with the default identity
without its module, and the novice's loss as given ("mse") where a discrete task trained with
cross-entropy. Schema 0 checkpoints named their folder's config.json by a hash.

`migrate` brings a record of any schema to the current one, so records compare field by field;
`name_form` leaves `ADDED`'s settings out again where they hold those values, so the hash that
names a folder and its table lines (`presets.RunEntry.run_hash`) stays what it was.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping

from dropdagger.novice.config import NoviceConfig
from dropdagger.rules import RULES

SCHEMA = 2
"""The identity schema this version writes (recorded as "schema" in every identity)."""


@dataclasses.dataclass(frozen=True)
class Added:
    """A setting schema 1 left out at `value` (the value that left runs as they had been);
    names leave it out at any of `unnamed`. `rule`: only in this rule's hyperparameters."""

    path: tuple[str, ...]
    value: object
    unnamed: tuple = ()
    rule: str = ""

    def applies(self, ident: Mapping) -> bool:
        return not self.rule or ident.get("rule") == self.rule

    def parent(self, ident: dict) -> dict | None:
        node = ident
        for key in self.path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        return node if isinstance(node, dict) else None


ADDED = (
    # dropout_inputs=None (the default) decided True on every task recorded before the option
    Added(("config", "novice", "dropout_inputs"), True, (None, True)),
    Added(("config", "novice", "output_bound"), None, (None,)),
    Added(("rule_params", "norm"), "l2", ("l2",), rule="dropout_dagger"),
)


RECORD_KEYS = ("version", "run_hash", "identity_hash")
"""What config.json holds beside the identity: the version, the folder's hash and (schema-0
folders) the hash that tied a checkpoint to it."""


def recorded_identity(saved: Mapping) -> dict:
    """The identity a config.json records (its `RECORD_KEYS` left out)."""
    return {k: v for k, v in saved.items() if k not in RECORD_KEYS}


class NewerSchema(ValueError):
    """A record written by a newer version of the package, whose schema this one cannot read."""


def schema_of(record: Mapping) -> int:
    """The schema a record was written in (1 where it names none)."""
    schema = record.get("schema", 1)
    if not isinstance(schema, int) or isinstance(schema, bool) or schema < 1:
        raise ValueError(f"identity schema must be a positive integer, got {schema!r}")
    if schema > SCHEMA:
        raise NewerSchema(f"written in identity schema {schema} by a newer dropdagger (this one reads up to "
                          f"{SCHEMA}): upgrade dropdagger to use it")
    return schema


def registered_class(rule_id: str) -> str:
    """"module:Class" of the class registered for a rule id ("" for an id none is registered for)."""
    try:
        cls = RULES.lookup(rule_id)
    except ValueError:
        return ""
    return f"{cls.__module__}:{cls.__qualname__}"


def migrate(record: Mapping, current: Mapping | None = None) -> dict:
    """`record` (an identity of any schema) in the current schema.

    `current`: the identity of the run the record is compared with; a schema-1 record of the same
    task whose loss is the given "mse" where `current` decided "cross_entropy" (a discrete task,
    which always trained with it) reads as "cross_entropy".

    Raises:
      NewerSchema: for a record of a newer schema.
    """
    ident = copy.deepcopy(dict(record))
    current = current or {}
    if schema_of(ident) == 1:
        for added in ADDED:
            parent = added.parent(ident)
            if parent is not None and added.applies(ident):
                parent.setdefault(added.path[-1], added.value)
        if "rule" in ident:
            ident.setdefault("rule_class", registered_class(ident["rule"]))
            ident.setdefault("rule_attributes", {})
        expert, now = ident.get("expert"), current.get("expert")
        if isinstance(expert, dict) and isinstance(now, Mapping) and "expert_class" in now and \
                "expert_class" not in expert and {k: v for k, v in now.items() if k != "expert_class"} == expert:
            expert["expert_class"] = now["expert_class"]  # the default identity names the class's module now
        novice = ident.get("config", {}).get("novice") if isinstance(ident.get("config"), dict) else None
        decided = current.get("config", {}).get("novice", {})
        if isinstance(novice, dict) and novice.get("loss") == "mse" and decided.get("loss") == "cross_entropy" \
                and current.get("task") == ident.get("task"):
            novice["loss"] = "cross_entropy"
    ident["schema"] = SCHEMA
    return ident


def name_form(setting: Mapping) -> dict:
    """A setting ({"rule", "rule_params", "config", ...}) as names hash it: `ADDED`'s settings
    left out where they hold a value schema 1 left out; "schema", "rule_class" and
    "rule_attributes" left out."""
    named = copy.deepcopy({k: v for k, v in setting.items() if k not in ("schema", "rule_class", "rule_attributes")})
    for added in ADDED:
        parent = added.parent(named)
        key = added.path[-1]
        if parent is not None and added.applies(named) and key in parent and \
                any(parent[key] is v or (v is not None and parent[key] == v) for v in added.unnamed):
            del parent[key]
    return named


def stamped(stamp: Mapping, recorded: Mapping | None, current: Mapping) -> dict | None:
    """The identity a checkpoint's stamp (the checkpoint or its checksum file) names, migrated:
    its own, or for a schema-0 stamp the folder's recorded config.json's where both name the
    same hash ("identity_hash"); None where it names none."""
    if "identity" in stamp:
        return migrate(stamp["identity"], current)
    tie = stamp.get("identity_hash")
    if isinstance(tie, str) and recorded is not None and recorded.get("identity_hash") == tie:
        return migrate(recorded_identity(recorded), current)
    return None


def identity_columns(rule: str, rule_params: Mapping, novice: NoviceConfig, seed: int) -> dict:
    """The columns that tell a run's rows apart in a results table."""
    return {"rule": rule, "tau": rule_params.get("tau", ""), "p": rule_params.get("p", ""),
            "dropout": novice.rate_label, "seed": seed}
