"""A service whose requests never touch the executor thread until they are small: taken by a thread of
its own, without the GIL, their sizes read in the C message before any Python object is made.

Why (issue 25): rclpy takes a request on the executor thread and converts all of it into Python
objects there, before any callback can look at it: one ``~/query_capacity_typed`` request with a
10**6-point joint trajectory stopped the id_node's control loop for 19-22 s (rclpy's conversion
alone: 16.5 s here; the C deserialization 0.25 s), and one at the largest accepted size (10**5
points) for 2.95 s. rclpy 7.1.6 has no serialized take for services, and its EventsExecutor no
guard conditions; so this module calls rcl itself through ``ctypes`` (whose foreign calls release
the GIL): ``rcl_take_request_with_info`` into a C message, a ``reader`` that looks at the C struct
(sizes first; anything big leaves as CDR bytes made by ``rmw_serialize``, in C), the C message
destroyed, and what the reader returned handed to the executor thread by a timer that drains a
queue. Responses go out with ``rcl_send_response`` from the caller's thread.

The C layouts are those of rosidl's C structs (``rosidl_runtime_c__String`` = data, size,
capacity; sequences likewise; ``rmw_service_info_t``, ``rmw_request_id_t`` of Jazzy's rmw with a
16-byte GUID); ``test/ros/test_raw_service.py`` checks them against rclpy's own conversion.
"""

from __future__ import annotations

import collections
import ctypes
import threading
import weakref
from typing import Any, Callable

from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.type_support import check_is_valid_msg_type, check_is_valid_srv_type

from coop_dynamics.nodes.rclpy_compat import quiet_at_shutdown

c_size = ctypes.c_size_t


class String(ctypes.Structure):
    """``rosidl_runtime_c__String``."""

    _fields_ = [("data", ctypes.c_void_p), ("size", c_size), ("capacity", c_size)]

    def text(self) -> bytes:
        return ctypes.string_at(self.data, self.size) if self.size else b""


class Sequence(ctypes.Structure):
    """Any ``rosidl_runtime_c__*__Sequence``."""

    _fields_ = [("data", ctypes.c_void_p), ("size", c_size), ("capacity", c_size)]

    def doubles(self) -> list[float]:
        return list((ctypes.c_double * self.size).from_address(self.data)) if self.size else []


class Time(ctypes.Structure):
    _fields_ = [("sec", ctypes.c_int32), ("nanosec", ctypes.c_uint32)]


class Header(ctypes.Structure):
    _fields_ = [("stamp", Time), ("frame_id", String)]


class JointTrajectory(ctypes.Structure):
    """``trajectory_msgs__msg__JointTrajectory``."""

    _fields_ = [("header", Header), ("joint_names", Sequence), ("points", Sequence)]


class _RequestId(ctypes.Structure):
    _fields_ = [("writer_guid", ctypes.c_int8 * 16), ("sequence_number", ctypes.c_int64)]


class _ServiceInfo(ctypes.Structure):
    _fields_ = [
        ("source_timestamp", ctypes.c_int64),
        ("received_timestamp", ctypes.c_int64),
        ("request_id", _RequestId),
    ]


class _Allocator(ctypes.Structure):
    _fields_ = [
        ("allocate", ctypes.c_void_p),
        ("deallocate", ctypes.c_void_p),
        ("reallocate", ctypes.c_void_p),
        ("zero_allocate", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
    ]


class _Bytes(ctypes.Structure):
    """``rcutils_uint8_array_t`` (= ``rmw_serialized_message_t``)."""

    _fields_ = [
        ("buffer", ctypes.c_void_p),
        ("buffer_length", c_size),
        ("buffer_capacity", c_size),
        ("allocator", _Allocator),
    ]


_lib: Any = None


def _rcl() -> Any:
    """librcl (already loaded by rclpy; its dependencies resolve rmw and rcutils symbols)."""
    global _lib
    if _lib is None:
        lib = ctypes.CDLL("librcl.so")
        lib.rcl_take_request_with_info.argtypes = [ctypes.c_void_p, ctypes.POINTER(_ServiceInfo), ctypes.c_void_p]
        lib.rcl_send_response.argtypes = [ctypes.c_void_p, ctypes.POINTER(_RequestId), ctypes.c_void_p]
        lib.rcutils_get_default_allocator.restype = _Allocator
        lib.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Bytes), c_size, ctypes.POINTER(_Allocator)]
        lib.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Bytes)]
        lib.rmw_serialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(_Bytes)]
        _lib = lib
    return _lib


def _pointer(capsule: Any) -> int:
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get = ctypes.pythonapi.PyCapsule_GetPointer
    get.restype, get.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return get(capsule, get_name(capsule))


class MessageType:
    """A generated message class's C functions (its metaclass's capsules)."""

    def __init__(self, cls: Any) -> None:
        meta = type(cls)
        check_is_valid_msg_type(cls)  # (imports the type support)
        self.cls = cls
        self.type_support = _pointer(meta._TYPE_SUPPORT)
        self.create = ctypes.CFUNCTYPE(ctypes.c_void_p)(_pointer(meta._CREATE_ROS_MESSAGE))
        self.destroy = ctypes.CFUNCTYPE(None, ctypes.c_void_p)(_pointer(meta._DESTROY_ROS_MESSAGE))
        # touches Python objects: PYFUNCTYPE keeps the GIL
        self.from_py = ctypes.PYFUNCTYPE(ctypes.c_bool, ctypes.py_object, ctypes.c_void_p)(
            _pointer(meta._CONVERT_FROM_PY)
        )


class SharedBytes:
    """Bytes in a POSIX shared-memory segment, for another process to read (:meth:`read`) without the GIL of
    this one ever being held for a copy: 18 MB (a 10**5-point trajectory) took ~21 ms to copy into a bytes
    object here, and as long again to pickle for the worker. The creator :meth:`close` s (unlinks) it once
    the reader is done (also when it is collected)."""

    def __init__(self, size: int) -> None:
        from multiprocessing import shared_memory

        self._shm = shared_memory.SharedMemory(create=True, size=max(size, 1))
        self.name, self.size = self._shm.name, size
        self._closer = weakref.finalize(self, _unlink, self._shm)

    def address(self) -> int:
        return ctypes.addressof(ctypes.c_char.from_buffer(self._shm.buf))

    def close(self) -> None:
        self._closer()

    def __reduce__(self) -> Any:  # travels to the worker as its name and size
        return (_SharedRef, (self.name, self.size))


class _SharedRef:
    """A :class:`SharedBytes` as the reading process sees it."""

    def __init__(self, name: str, size: int) -> None:
        self.name, self.size = name, size


def read_shared(ref: Any) -> bytes:
    """The bytes of a :class:`SharedBytes` (in the reading process; bytes pass through unchanged)."""
    if isinstance(ref, (bytes, bytearray, memoryview)):
        return bytes(ref)
    from multiprocessing import resource_tracker, shared_memory

    shm = shared_memory.SharedMemory(name=ref.name)
    try:
        return bytes(shm.buf[: ref.size])
    finally:
        shm.close()
        try:  # (attaching registered it with the resource tracker, Python < 3.13: the creator unlinks it)
            resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
        except Exception:  # noqa: BLE001 - in the creator's own process it is registered once only
            pass


def _unlink(shm: Any) -> None:
    try:
        shm.close()
        shm.unlink()
    except (OSError, BufferError):
        pass


def serialize_c(address: int, message_type: MessageType, shared: bool = False) -> Any:
    """The CDR bytes of the C message at ``address`` (``rmw_serialize``, without the GIL): as ``bytes``, or
    with ``shared`` as :class:`SharedBytes` (copied by ``ctypes.memmove``, without the GIL either)."""
    lib = _rcl()
    out = _Bytes()
    allocator = lib.rcutils_get_default_allocator()
    if lib.rcutils_uint8_array_init(ctypes.byref(out), 0, ctypes.byref(allocator)) != 0:
        raise MemoryError("rcutils_uint8_array_init failed")
    try:
        if lib.rmw_serialize(address, message_type.type_support, ctypes.byref(out)) != 0:
            raise ValueError("rmw_serialize failed")
        if not shared:
            return ctypes.string_at(out.buffer, out.buffer_length)
        data = SharedBytes(out.buffer_length)
        ctypes.memmove(data.address(), out.buffer, out.buffer_length)
        return data
    finally:
        lib.rcutils_uint8_array_fini(ctypes.byref(out))


def _trim_heap() -> None:
    """Give the freed memory of a large request back to the system (glibc keeps it otherwise)."""
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):
        pass


class RawService:
    """``srv_type`` served at ``name`` of ``node``, its requests taken by a thread (see the module docstring).

    Args:
        node: the rclpy node (its handle creates the service; it is not one of the node's services,
            so no executor takes its requests).
        srv_type: the generated service type.
        name: the service name (``~/...`` allowed).
        qos: the QoS profile.
        reader: ``reader(address)`` in the taking thread: turns the C request at ``address`` into
            whatever the handler gets (it must not keep the address: the message is destroyed after).
        handler: ``handler(item, reply)`` in the executor thread; ``reply(response)`` sends the answer.
        period: s between the taking thread's looks for a request, and the executor's for a taken one.
    """

    def __init__(
        self,
        node: Any,
        srv_type: Any,
        name: str,
        qos: Any,
        reader: Callable[[int], Any],
        handler: Callable[[Any, Callable[[Any], None]], None],
        period: float = 0.01,
    ) -> None:
        check_is_valid_srv_type(srv_type)
        self._request = MessageType(srv_type.Request)
        self._response = MessageType(srv_type.Response)
        with node.handle:
            self.handle = _rclpy.Service(node.handle, srv_type, name, qos.get_c_qos_profile())
        self.name = self.handle.name
        self._address = self.handle.pointer
        self._reader, self._handler = reader, handler
        self._taken: collections.deque[tuple[Any, _RequestId]] = collections.deque()
        self._stop = threading.Event()
        self._period = period
        self._send_lock = threading.Lock()
        self.taken = 0
        # (quiet_at_shutdown: a SIGINT raised inside it while the context goes down is a normal stop, not [FATAL])
        self._timer = node.create_timer(
            period, quiet_at_shutdown(node, self._drain), clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._thread = threading.Thread(target=self._take_loop, name=f"take {self.name}", daemon=True)
        self._thread.start()

    def _take_loop(self) -> None:
        lib = _rcl()
        message = 0
        while not self._stop.is_set():
            if not message:
                message = self._request.create()
            info = _ServiceInfo()
            if lib.rcl_take_request_with_info(self._address, ctypes.byref(info), message) != 0:
                self._stop.wait(self._period)  # nothing there (RCL_RET_SERVICE_TAKE_FAILED)
                continue
            try:
                item = self._reader(message)
            except Exception as exc:  # noqa: BLE001 - a bug must not end the thread: the client gets the reason
                item = exc
            finally:
                self._request.destroy(message)  # (a large one: freed in C, without the GIL)
                message = 0
            if getattr(item, "large", False):
                _trim_heap()
            self.taken += 1
            self._taken.append((item, _RequestId.from_buffer_copy(info.request_id)))
        if message:
            self._request.destroy(message)

    def _drain(self) -> None:
        while self._taken:
            item, request_id = self._taken.popleft()
            self._handler(item, lambda response, rid=request_id: self.send(response, rid))

    def send(self, response: Any, request_id: _RequestId) -> None:
        """Send ``response`` (a ``srv_type.Response``) to the request ``request_id``."""
        message = self._response.create()
        try:
            if not self._response.from_py(response, message):
                raise ValueError(f"cannot convert the response of {self.name}")
            with self._send_lock:
                if self._stop.is_set():
                    return
                ret = _rcl().rcl_send_response(self._address, ctypes.byref(request_id), message)
            if ret != 0:
                raise RuntimeError(f"rcl_send_response failed ({ret})")
        finally:
            self._response.destroy(message)

    def close(self) -> None:
        """Stop taking and sending, then destroy the service (before its node is destroyed)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        with self._send_lock:
            self._timer.cancel()
            self.handle.destroy_when_not_in_use()
