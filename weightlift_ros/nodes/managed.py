"""A managed (lifecycle) node with a hot loop, as the drivers are (docs/interfaces.md,
"Lifecycle"): the transitions mapped onto four methods a node fills in - ``_configure`` (load and
create the interfaces through :meth:`ManagedHotNode._own`; a :class:`StartupError` fails the
transition), ``_activate``, ``_deactivate`` and ``_release`` (destroy what ``_own`` took) - and
``autostart``, which runs configure and activate at construction."""

from __future__ import annotations

from typing import Any

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.nodes.runner import HotLifecycleNode

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class ManagedHotNode(HotLifecycleNode):
    configured = False
    _failure = ""                       # why the last configure failed

    def _autostart(self) -> None:
        """configure + activate now; a failure stops the start with why."""
        if self.trigger_configure() != SUCCESS:
            raise StartupError(self._failure or "configure failed")
        if self.trigger_activate() != SUCCESS:
            raise StartupError("activate failed")

    def _configure(self) -> None:
        raise NotImplementedError

    def _activate(self) -> None:
        raise NotImplementedError

    def _deactivate(self) -> None:
        raise NotImplementedError

    def _own(self, entity: Any, destroy: Any) -> Any:
        """``entity``, destroyed by ``destroy(entity)`` when configure is undone."""
        self._entities.append((entity, destroy))
        return entity

    def _release(self) -> None:
        """Undo configure: every interface it made."""
        self.configured = False
        for entity, destroy in reversed(getattr(self, "_entities", [])):
            destroy(entity)
        self._entities: list[tuple[Any, Any]] = []

    def on_configure(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._entities = []
        try:
            self._configure()
        except StartupError as e:
            self._failure = str(e)
            self.get_logger().error(f"configure failed: {e}")
            self._release()
            return FAILURE
        self.configured = True
        return SUCCESS

    def on_activate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._activate()
        return SUCCESS

    def on_deactivate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        return SUCCESS

    def on_cleanup(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS

    def on_shutdown(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        self._release()
        return SUCCESS

    def on_error(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        self._release()
        return SUCCESS
