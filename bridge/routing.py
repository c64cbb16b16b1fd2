"""MAVLink routing rules for the frames the bridge forwards unchanged.

Follows the MAVLink routing guide: learn which link each (system, component) is on from the
source ids of what arrives; forward broadcasts (no target, or target system 0) to every other
link; forward a targeted frame only to the links its target was seen on; never send a frame back
out of the link it came in on; keep frames addressed to this component for ourselves.
"""

from __future__ import annotations

from collections import defaultdict

from .mavlink_link import Frame


class Router:
    def __init__(self, system_id: int, component_id: int, link_names: list[str]):
        self.system_id = system_id
        self.component_id = component_id
        self.link_names = list(link_names)
        self._seen: dict[tuple[int, int], set[str]] = defaultdict(set)

    def learn(self, frame: Frame) -> None:
        if frame.msg is not None:
            self._seen[(frame.src_system, frame.src_component)].add(frame.link)

    def links_of_system(self, system: int) -> set[str]:
        out: set[str] = set()
        for (sysid, _), links in self._seen.items():
            if sysid == system:
                out |= links
        return out

    def destinations(self, frame: Frame) -> list[str]:
        """Links to forward ``frame`` to (possibly none)."""
        others = [n for n in self.link_names if n != frame.link]
        target_system = getattr(frame.msg, "target_system", 0) or 0
        target_component = getattr(frame.msg, "target_component", 0) or 0
        if target_system == 0:
            return others  # broadcast, or a message without a target (unknown ids included)
        if target_system == self.system_id and target_component == self.component_id:
            return []  # addressed to the bridge itself
        if target_component == 0:
            where = self.links_of_system(target_system)
        else:
            where = self._seen.get((target_system, target_component), set())
        return [n for n in others if n in where]
