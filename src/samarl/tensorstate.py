"""A dataclass of tensors that share a leading batch axis, with the few operations a batched
simulator needs: partial reset by index, cloning, moving to a device.

Every layer's state (AUVs, targets, currents, tracker, autopilot) is one of these, so the
environment can reset a subset of its B worlds without knowing what the layers keep.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import torch

T = TypeVar("T", bound="TensorState")


@dataclasses.dataclass
class TensorState:
    """Base class: every field is a tensor with the batch axis first (or a nested TensorState)."""

    def _fields(self):
        for f in dataclasses.fields(self):
            yield f.name, getattr(self, f.name)

    def assign_(self: T, index: torch.Tensor, other: T) -> T:
        """In place: rows `index` (long [k]) of every field take the values of `other` (batch k)."""
        for name, value in self._fields():
            src = getattr(other, name)
            if isinstance(value, TensorState):
                value.assign_(index, src)
            elif isinstance(value, torch.Tensor):
                value[index] = src.to(value.dtype)
        return self

    def clone(self: T) -> T:
        kwargs = {name: (v.clone() if isinstance(v, (torch.Tensor, TensorState)) else v) for name, v in self._fields()}
        return type(self)(**kwargs)

    def to(self: T, device: torch.device | str) -> T:
        kwargs = {
            name: (v.to(device) if isinstance(v, (torch.Tensor, TensorState)) else v) for name, v in self._fields()
        }
        return type(self)(**kwargs)

    def as_dict(self) -> dict[str, Any]:
        """The tensor fields as a dict, nested states as nested dicts: a checkpoint's form, with no
        class names. Other fields (a configuration, a size) are the owner's settings, not state."""
        return {
            name: (v.as_dict() if isinstance(v, TensorState) else v.clone())
            for name, v in self._fields()
            if isinstance(v, (torch.Tensor, TensorState))
        }

    def from_dict(self: T, data: dict[str, Any]) -> T:
        """A state of this one's type, nested types included, holding the tensors of `data` (from
        `as_dict`) and this one's other fields."""
        names = sorted(name for name, v in self._fields() if isinstance(v, (torch.Tensor, TensorState)))
        if sorted(data) != names:
            raise ValueError(f"a saved {type(self).__name__} has fields {sorted(data)}, expected {names}")
        return type(self)(
            **{
                name: (v.from_dict(data[name]) if isinstance(v, TensorState) else data.get(name, v))
                for name, v in self._fields()
            }
        )

    def select(self: T, index: torch.Tensor) -> T:
        """A new state holding only the rows `index` of the batch."""
        kwargs = {
            name: (v[index] if isinstance(v, torch.Tensor) else v.select(index) if isinstance(v, TensorState) else v)
            for name, v in self._fields()
        }
        return type(self)(**kwargs)
