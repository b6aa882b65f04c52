"""Kernels compiled once and called by symbol: :func:`separate` (issue 25, the cold compile).

numba links the LLVM IR of every callee into its caller's module and optimises and generates
machine code for the whole linked module, at every level of the call tree: a kernel called from
kernels ``d`` levels up is compiled ``d + 1`` times, with everything it calls (a cached callee
too: numba's cache keeps its bitcode "for further inlining"). A kernel made with
:func:`separate` is compiled once, into its own library; its callers call it by a symbol name
that depends only on the kernel and its argument types, not on the process (numba's own names
carry a per-process counter), and that is bound to the compiled function's address when the
kernel is compiled or loaded from the cache. A cached caller reloads the kernels it calls by
symbol before its own code is loaded (numba's ``reload_init`` hook, as numba's parallel
backend reloads its threading layer).

The price is the call: no inlining across it, and the arguments passed in numba's calling
convention. So only kernels that do a lot of work per call are separate (a shot, a Newton
solve, a search), never one called inside an integration step (docs/speed.md).
"""

from __future__ import annotations

import hashlib
import importlib

from llvmlite import binding as llvm
from numba.core import cgutils, compiler, imputils, types
from numba.core.registry import CPUDispatcher, cpu_target

#: Whether callers call by symbol: a code library's ``_reload_init`` (the hook that reloads the
#: callees of a cached caller) is numba 0.63's; before, separate kernels are linked as numba does.
BY_SYMBOL = hasattr(cpu_target.target_context.codegen().create_library("delens.linking.probe"), "_reload_init")

#: The symbols bound so far: name -> address (one binding per process and kernel overload).
BOUND: dict[str, int] = {}


def symbol_name(module: str, qualname: str, argtypes) -> str:
    """The process-independent symbol of a separate kernel's overload."""
    digest = hashlib.sha256(repr(tuple(str(t) for t in argtypes)).encode()).hexdigest()[:20]
    return f"delens.separate.{module}.{qualname}.{digest}"


class Reload:
    """The ``reload_init`` hook of a caller: compile or load the separate kernel's overload (which
    binds its symbol) before the caller's cached code is loaded. Picklable (it is cached with the
    caller)."""

    __slots__ = ("module", "qualname", "argtypes")

    def __init__(self, module, qualname, argtypes):
        self.module = module
        self.qualname = qualname
        self.argtypes = tuple(argtypes)

    def __reduce__(self):
        return (Reload, (self.module, self.qualname, self.argtypes))

    def __eq__(self, other):
        return isinstance(other, Reload) and (self.module, self.qualname, self.argtypes) == (
            other.module,
            other.qualname,
            other.argtypes,
        )

    def __hash__(self):
        return hash((self.module, self.qualname, self.argtypes))

    def __call__(self):
        dispatcher = getattr(importlib.import_module(self.module), self.qualname)
        dispatcher.compile(self.argtypes)


def _call_by_symbol(fndesc, name, reload):
    """A lowering of a call to ``fndesc`` through the symbol ``name`` (numba's ``user_function``
    without the linking library)."""

    def imp(context, builder, sig, args):
        context.active_code_library._reload_init.add(reload)
        fnty = context.call_conv.get_function_type(fndesc.restype, fndesc.argtypes)
        fn = cgutils.get_or_insert_function(builder.module, fnty, name)
        context.call_conv.decorate_function(fn, fndesc.args, fndesc.argtypes, noalias=fndesc.noalias)
        status, retval = context.call_conv.call_function(builder, fn, fndesc.restype, fndesc.argtypes, args)
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        retval = imputils.fix_returning_optional(context, builder, sig, status, retval)
        return imputils.impl_ret_new_ref(context, builder, fndesc.restype, retval)

    imp.signature = fndesc.argtypes
    imp.libs = ()
    return imp


def plain_type(numba_type):
    """The type a separate kernel is compiled for from an argument of ``numba_type``: without
    its literal value, an IntEnum member as its integer."""
    numba_type = types.unliteral(numba_type)
    return numba_type.dtype if isinstance(numba_type, types.IntEnumMember) else numba_type


class PlainDispatcher(CPUDispatcher):
    """A numba dispatcher compiled, for calls from other kernels, for the :func:`plain_type` of
    its arguments: a call with a literal ``0`` or ``True``, or an IntEnum code, uses the kernel
    compiled for ``int64`` or ``bool`` (numba would compile, and link, one copy per literal value
    and per enum class)."""

    def get_call_template(self, args, kws):
        return super().get_call_template(tuple(plain_type(a) for a in args), {k: plain_type(v) for k, v in kws.items()})


class SeparateDispatcher(PlainDispatcher):
    """A :class:`PlainDispatcher` whose overloads its callers call by symbol (module docstring)."""

    def add_overload(self, cres):
        super().add_overload(cres)
        if cres.objectmode or not BY_SYMBOL:
            return
        function = self.py_func
        argtypes = tuple(cres.signature.args)
        name = symbol_name(function.__module__, function.__qualname__, argtypes)
        address = cres.library.get_pointer_to_function(cres.fndesc.mangled_name)
        if not address:
            raise RuntimeError(f"{function.__qualname__}{argtypes}: no native function {cres.fndesc.mangled_name}")
        llvm.add_symbol(name, address)
        BOUND[name] = address
        selector = self.targetctx._defns[cres.entry_point]
        impl = _call_by_symbol(cres.fndesc, name, Reload(function.__module__, function.__qualname__, argtypes))
        selector.versions = [(signature, impl) for signature, _linked in selector.versions]
        selector._cache.clear()


_NUMBA_REBUILD = compiler.CompileResult._rebuild.__func__


def _rebuild(cls, *args, **kwargs):
    """numba's rebuild of a cached kernel, whose library then keeps the kernel's reload hooks:
    numba's loaded library has none, so a caller compiled later that links it lost the hooks of
    the separate kernels its code calls (a null call in a process loading that caller)."""
    result = _NUMBA_REBUILD(cls, *args, **kwargs)
    if result.reload_init:
        result.library._reload_init.update(result.reload_init)
    return result


if BY_SYMBOL:
    compiler.CompileResult._rebuild = classmethod(_rebuild)


def _decorator(dispatcher_class, options):
    cache = options.pop("cache", False)
    targetoptions = dict(options, nopython=True)

    def decorate(function):
        dispatcher = dispatcher_class(py_func=function, locals={}, targetoptions=targetoptions)
        if cache:
            dispatcher.enable_caching()
        return dispatcher

    return decorate


def plain(**options):
    """A decorator like ``numba.njit(**options)`` (``cache`` included) whose kernel is compiled
    once per plain argument type (:class:`PlainDispatcher`), linked into its callers as numba does."""
    return _decorator(PlainDispatcher, options)


def separate(**options):
    """A decorator like ``numba.njit(**options)`` (``cache`` included) whose kernel is compiled
    once and called by symbol (:class:`SeparateDispatcher`)."""
    return _decorator(SeparateDispatcher, options)
