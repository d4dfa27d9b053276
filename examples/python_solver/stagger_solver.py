"""A constraint module written in Python from docs/method.md and docs/protocol.md alone: the penalty method
(Eq. 23, method.md 5.6) and the literal staggered scheme (Eq. 31, method.md 5.1), speaking Stagger's protocol
(version 2) with the messages protoc generated from proto/messages.proto and proto/scene.proto.

    coordinator --scene scenes/slider_crank.pbtxt --constraint-solver penalty --eps 1e-3 \\
                --constraint-module build/examples/python_solver/stagger_python_solver

The coordinator starts it as `PATH --scene FILE --endpoint ENDPOINT` (over tcp also `--curve-key KEY
--curve-clients PUB`: the module is then the CURVE server of its link and admits only the coordinator's key).
It connects a REP socket to ENDPOINT and answers Hello, Init, Pass, ConCommit and Shutdown; it leaves
HelloReply.pass_link false, so the coordinator runs the pass loop (method.md section 4)."""
import argparse
import os
import re
import sys

import numpy as np
import zmq
from google.protobuf import text_format

import messages_pb2
import scene_pb2
from model import Model, Unsupported

PROTOCOL_VERSION = 2
FNV_OFFSET, FNV_PRIME = 14695981039346656037, 1099511628211


def scene_digest(scene):
    """FNV-1a 64 of the deterministic serialization of the scene without name, description and solver."""
    copy = scene_pb2.Scene()
    copy.CopyFrom(scene)
    for field in ("name", "description", "solver"):
        copy.ClearField(field)
    h = FNV_OFFSET
    for byte in copy.SerializeToString(deterministic=True):
        h = ((h ^ byte) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


class ProtocolError(Exception):
    """Answered as Reply.error with this code."""

    def __init__(self, message, code=messages_pb2.ErrorReply.BAD_MESSAGE):
        super().__init__(message)
        self.code = code


class Penalty:
    """lambda = Phi(qh, vh, t) / eps on every row (method.md 5.6); nothing to commit."""

    def __init__(self, model, eps, h):
        if not eps > 0.0:
            raise ProtocolError("penalty needs eps > 0, got %r" % eps, messages_pb2.ErrorReply.HANDSHAKE)
        self.model, self.eps = model, eps

    def init(self, q, v, lam, t0):
        pass

    def pass_(self, q, v, w, a_free, t, h):
        B = self.model.jacobian(q, t)
        lam = [p / self.eps for p in self.model.phi(q, v, t)]
        return lam, Model.force(B, lam), B

    def commit(self, q, v, t):
        pass


class Staggered:
    """The literal scheme (method.md 5.1): (D + delta^2 S) lambda = rhs by Cholesky,
    H row: D_i = eps, rhs_i = eps hl_i + delta ((B w)_i + dPhi_i/dt); NH row: D_i = delta eps,
    rhs_i = delta eps hl_i + delta^2 ((B a_free)_i + g_i); hl = lambda^n + delta lambda_d^n.
    Commit: lambda_d^{n+1} = (lambda - hl)/delta, lambda^{n+1} = lambda of the last pass."""

    def __init__(self, model, eps, h):
        if not eps >= 0.0:
            raise ProtocolError("staggered needs eps >= 0, got %r" % eps, messages_pb2.ErrorReply.HANDSHAKE)
        self.model, self.eps, self.h = model, eps, h
        self.inv_mass = np.array(model.inv_mass)
        self.nh = np.array(model.nonholonomic, dtype=bool)

    def init(self, q, v, lam, t0):
        self.lam = np.array(lam, dtype=float)
        self.lam_d = np.zeros(self.model.m)  # consistent (method.md section 2)
        self.last = None

    def pass_(self, q, v, w, a_free, t, h):
        delta = 0.5 * (h if h > 0.0 else self.h)
        B = np.array(self.model.jacobian(q, t)).reshape(self.model.m, self.model.n)
        S = (B * self.inv_mass) @ B.T
        hl = self.lam + delta * self.lam_d
        diag = np.where(self.nh, delta * self.eps, self.eps)
        rhs = np.empty(self.model.m)
        holo = ~self.nh
        rhs[holo] = (self.eps * hl + delta * (B @ np.array(w) + np.array(self.model.phi_t(q, t))))[holo]
        if self.nh.any():
            Ba = B @ np.array(a_free) + np.array(self.model.g(q, v, t))
            rhs[self.nh] = (delta * self.eps * hl + delta * delta * Ba)[self.nh]
        A = delta * delta * S + np.diag(diag)
        try:
            L = np.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            raise ProtocolError("plain Cholesky of eps*I + delta^2*S failed: not positive definite",
                                messages_pb2.ErrorReply.SOLVER_FAILED) from None
        lam = np.linalg.solve(L.T, np.linalg.solve(L, rhs))
        if not np.all(np.isfinite(lam)):
            raise ProtocolError("lambda is not finite at t = %r" % t, messages_pb2.ErrorReply.SOLVER_FAILED)
        self.last = (lam, hl, delta)
        return list(lam), list(B.T @ lam), B

    def commit(self, q, v, t):
        if self.last is None:
            raise ProtocolError("ConCommit without a pass in this step")
        lam, hl, delta = self.last
        self.lam_d = (lam - hl) / delta
        self.lam = lam
        self.last = None


METHODS = {"penalty": Penalty, "staggered": Staggered}


def condition(B, inv_mass):
    """cond_2(S), S = B M^-1 B^T, from its eigenvalues (method.md section 5; infinity when S is singular)."""
    if len(B) == 0:
        return 0.0
    S = (np.array(B) * np.array(inv_mass)) @ np.array(B).T
    values = np.linalg.eigvalsh(S)
    return float(values[-1] / values[0]) if values[0] > 0.0 else float("inf")


class Module:
    """The state of one session: the scene's model, and the method chosen by Hello."""

    def __init__(self, scene):
        self.scene, self.model, self.digest = scene, Model(scene), scene_digest(scene)
        self.method = None

    def hello(self, hello, reply):
        checks = [(hello.protocol_version == PROTOCOL_VERSION, "protocol_version %d, expected %d"
                   % (hello.protocol_version, PROTOCOL_VERSION)),
                  (hello.expected_role == "constraint", "expected_role '%s', this is 'constraint'" % hello.expected_role),
                  (hello.scene_digest == self.digest, "scene digest differs: %016x, this module loaded %016x"
                   % (hello.scene_digest, self.digest)),
                  (hello.n == self.model.n, "n is %d, the scene has %d" % (hello.n, self.model.n)),
                  (hello.m == self.model.m, "m is %d, the scene has %d" % (hello.m, self.model.m))]
        for ok, what in checks:
            if not ok:
                raise ProtocolError("Hello: " + what, messages_pb2.ErrorReply.HANDSHAKE)
        name = hello.solver.method_name
        if name not in METHODS:
            raise ProtocolError("Hello.solver.method_name '%s': this module implements %s"
                                % (name, ", ".join(sorted(METHODS))), messages_pb2.ErrorReply.HANDSHAKE)
        self.method = METHODS[name](self.model, hello.solver.eps, hello.h)
        self.t0 = hello.t0
        r = reply.hello
        r.protocol_version, r.role, r.scene_digest = PROTOCOL_VERSION, "constraint", self.digest
        r.n, r.m, r.pid = self.model.n, self.model.m, os.getpid()

    def handle(self, request, reply):
        body = request.WhichOneof("body")
        if body == "hello":
            self.hello(request.hello, reply)
        elif self.method is None and body != "shutdown":
            raise ProtocolError("request '%s' before Hello" % body)
        elif body == "init":
            self.method.init(list(request.init.q), list(request.init.v), list(getattr(request.init, "lambda")), self.t0)
            reply.ack.SetInParent()
        elif body == "pass":
            pass_ = getattr(request, "pass")  # a Python keyword: the field is reached by name
            p = pass_.point
            lam, f, B = self.method.pass_(list(p.q), list(p.v), list(p.w), list(p.a_free), pass_.t, pass_.h)
            getattr(reply.force, "lambda").extend(lam)
            reply.force.f.extend(f)
            reply.force.cond_s = condition(B, self.model.inv_mass) if self.model.m <= 64 else 0.0
        elif body == "con_commit":
            c = request.con_commit
            self.method.commit(list(c.q), list(c.v), c.t)
            reply.committed.SetInParent()
        elif body == "shutdown":
            reply.ack.SetInParent()
        else:
            raise ProtocolError("request '%s' is not implemented by this module (Hello, Init, Pass, ConCommit, "
                                "Shutdown)" % body, messages_pb2.ErrorReply.NOT_IMPLEMENTED)


def read_key(path, which):
    """A key of a CZMQ certificate file (stagger_keygen, the coordinator's per-run keys): `which = "..."`."""
    with open(path) as f:
        match = re.search(r'%s\s*=\s*"([^"]+)"' % which, f.read())
    if not match:
        sys.exit("stagger_solver: %s has no %s" % (path, which))
    return match.group(1).encode()


def open_socket(ctx, args):
    socket = ctx.socket(zmq.REP)
    socket.linger = 0
    if args.curve_key:
        # The CURVE server of this link with the run's key pair. A client must know this module's public key,
        # which only the run's private 0700 folder and the coordinator hold; this example runs no ZAP handler,
        # so it does not check the client's key against --curve-clients as Stagger's own modules do.
        socket.curve_secretkey = read_key(args.curve_key, "secret-key")
        socket.curve_publickey = read_key(args.curve_key, "public-key")
        socket.curve_server = True
    socket.connect(args.endpoint)
    return socket


def serve(module, socket, idle_ms):
    while True:
        if socket.poll(idle_ms) == 0:
            return 3  # no coordinator for idle_ms
        frame = socket.recv()
        request, reply = messages_pb2.Request(), messages_pb2.Reply()
        try:
            request.ParseFromString(frame)
        except Exception:
            reply.error.message, reply.error.code = "request does not parse", messages_pb2.ErrorReply.BAD_MESSAGE
        else:
            reply.seq = request.seq
            try:
                module.handle(request, reply)
            except ProtocolError as e:
                reply.ClearField("body")
                reply.error.message, reply.error.code = "python solver: %s" % e, e.code
        socket.send(reply.SerializeToString())
        if request.WhichOneof("body") == "shutdown":
            return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", required=True)
    parser.add_argument("--endpoint", required=True)
    parser.add_argument("--curve-key")
    parser.add_argument("--curve-clients")
    parser.add_argument("--idle-timeout-ms", type=int, default=30000)
    args = parser.parse_args()
    scene = scene_pb2.Scene()
    with open(args.scene) as f:
        text_format.Parse(f.read(), scene)
    try:
        module = Module(scene)
    except Unsupported as e:
        print("stagger_solver: %s" % e, file=sys.stderr)
        return 2
    ctx = zmq.Context()
    try:
        return serve(module, open_socket(ctx, args), args.idle_timeout_ms)
    finally:
        ctx.destroy(linger=0)


if __name__ == "__main__":
    sys.exit(main())
