"""The jointlab Python client against the real server.

Each server is `jointlab serve` on a free loopback port (--listen 127.0.0.1:0, the port read
from --port-file) with a database in a fresh temporary directory. The binary is
$JOINTLAB_BINARY; without it every test is skipped, saying so.

    JOINTLAB_BINARY=build/jointlab PYTHONPATH=clients/python \\
        python3 -m unittest discover -s clients/python/tests -v

Jobs are the cheapest there are: half a second of simulated plant (tens of milliseconds),
an identification that fails at once, a long identification cancelled as soon as it runs.
"""

import contextlib
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import unittest
import urllib.request

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.dirname(HERE)  # clients/python

try:
    import jointlab
except ImportError:  # run without PYTHONPATH: the source tree beside the tests
    sys.path.insert(0, SOURCE)
    import jointlab

try:
    import numpy
except ImportError:
    numpy = None

BINARY = os.environ.get("JOINTLAB_BINARY", "")
SKIP_REASON = (
    "JOINTLAB_BINARY is not set: set it to the jointlab server binary to run these tests"
    if not BINARY
    else "JOINTLAB_BINARY=%s is not an executable file" % BINARY
)
HAVE_BINARY = bool(BINARY) and os.path.isfile(BINARY) and os.access(BINARY, os.X_OK)
# Deadlines are multiplied by JOINTLAB_TEST_TIME_FACTOR (>= 1; sanitizer builds set it).
try:
    FACTOR = max(1.0, float(os.environ.get("JOINTLAB_TEST_TIME_FACTOR") or 1))
except ValueError:
    FACTOR = 1.0
WAIT = 60 * FACTOR  # generous: the tests wait for things, they never assert how fast

# A simulation of half a second of plant at the paper's step: tens of milliseconds of work.
FAST = {"type": "simulate", "plots": False, "reference": {"kind": "sine", "duration": 0.5}}
# An identification that runs far longer than any test waits: cancelled once it runs.
LONG = {"type": "identify", "plots": False, "rknn": {"iterations": 100000}}


def wait_until(pred, timeout=30.0, step=0.02):
    end = time.monotonic() + timeout * FACTOR
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()


class Server:
    """`jointlab serve` on 127.0.0.1:<free port> with a temporary database directory."""

    def __init__(self, workers=2, token=None):
        self.dir = tempfile.mkdtemp(prefix="jointlab_py_")
        port_file = os.path.join(self.dir, "port")
        args = [BINARY, "serve", "--db", os.path.join(self.dir, "jointlab.db"),
                "--listen", "127.0.0.1:0", "--port-file", port_file,
                "--workers", str(workers)]
        if token:
            token_file = os.path.join(self.dir, "token")
            with open(token_file, "w") as f:
                f.write(token + "\n")
            os.chmod(token_file, 0o600)
            args += ["--token-file", token_file]
        self.log_path = os.path.join(self.dir, "server.log")
        self._log = open(self.log_path, "wb")
        # cwd: the temporary directory, so that no ./web of the caller is served.
        self.proc = subprocess.Popen(args, cwd=self.dir, stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT)
        try:
            ok = wait_until(lambda: self._port(port_file) or self.proc.poll() is not None, 30)
            if not ok or self.proc.poll() is not None:
                raise RuntimeError("jointlab serve did not start:\n" + self.log())
            self.port = self._port(port_file)
            self.url = "http://127.0.0.1:%d" % self.port
            if not wait_until(self._healthy, 30, 0.05):
                raise RuntimeError("jointlab serve does not answer /healthz:\n" + self.log())
        except BaseException:
            self.stop()
            raise

    @staticmethod
    def _port(path):
        try:
            with open(path) as f:
                text = f.read().strip()
            return int(text) if text else 0
        except (OSError, ValueError):
            return 0

    def _healthy(self):
        try:
            with urllib.request.urlopen(self.url + "/healthz", timeout=2) as r:
                return r.status == 200
        except OSError:
            return False

    def log(self):
        try:
            with open(self.log_path, "rb") as f:
                return f.read().decode("utf-8", "replace")[-4000:]
        except OSError:
            return ""

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15 * FACTOR)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(15)
        self._log.close()
        shutil.rmtree(self.dir, ignore_errors=True)


SERVER = None


def setUpModule():
    global SERVER
    if not HAVE_BINARY:
        raise unittest.SkipTest(SKIP_REASON)
    SERVER = Server(workers=2)


def tearDownModule():
    if SERVER is not None:
        SERVER.stop()


class ClientTestCase(unittest.TestCase):
    def setUp(self):
        self._saved_token = os.environ.pop("JOINTLAB_TOKEN", None)
        self.client = jointlab.Client(SERVER.url, token="", timeout=30)

    def tearDown(self):
        if self._saved_token is not None:
            os.environ["JOINTLAB_TOKEN"] = self._saved_token

    def assertApiError(self, status, code, fn, *args, **kw):
        with self.assertRaises(jointlab.ApiError) as cm:
            fn(*args, **kw)
        e = cm.exception
        self.assertEqual(e.status, status, str(e))
        self.assertEqual(e.code, code, str(e))
        return e


class ServerTest(ClientTestCase):
    def test_health_openapi_and_defaults(self):
        self.assertEqual(self.client.health()["status"], "ok")
        doc = self.client.openapi()
        self.assertIn("/api/v1/jobs", doc["paths"])
        sim = self.client.spec_defaults("simulate")
        self.assertEqual(sim["type"], "simulate")
        self.assertIn("reference", sim)

    def test_unknown_job_is_404_and_bad_id_names_the_field(self):
        self.assertApiError(404, "not_found", self.client.get_job, "0" * 26)
        e = self.assertApiError(400, "invalid_id", self.client.get_job, "Not-An-Id")
        self.assertEqual(e.field, "id")

    def test_no_server_is_a_transport_error(self):
        import socket

        with socket.socket() as s:  # a port that nothing listens on
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        c = jointlab.Client("http://127.0.0.1:%d" % port, token="", retries=0, timeout=5)
        with self.assertRaises(jointlab.TransportError):
            c.health()


class DatasetTest(ClientTestCase):
    def test_upload_from_lists_get_list_delete(self):
        dt = 0.002
        t = [k * dt for k in range(50)]
        u = [math.sin(2 * math.pi * x) for x in t]
        y = [0.9 * v for v in u]
        ds = self.client.upload_dataset(t=t, u=u, y=y, unit="deg", name="lists")
        self.assertEqual((ds.name, ds.unit, ds.rows), ("lists", "deg", 50))
        self.assertAlmostEqual(ds.dt, dt, places=12)
        self.assertEqual(ds.columns, ["t", "u", "y"])
        self.assertIn(ds.id, [d.id for d in self.client.datasets()])

        got = jointlab.Client(SERVER.url, token="", numpy=False).get_dataset(ds.id)
        self.assertIsInstance(got["u"], list)
        self.assertEqual(got["u"], u)  # shortest round-trip floats both ways
        self.assertEqual(got["y"], y)

        meta = self.client.get_dataset(ds.id, data=False)
        self.assertEqual(meta.rows, 50)
        deleted = ds.delete()
        self.assertEqual(deleted["deleted"]["datasets"], [ds.id])
        self.assertApiError(404, "not_found", self.client.get_dataset, ds.id)

    @unittest.skipIf(numpy is None, "NumPy is not importable here (it is optional)")
    def test_upload_from_numpy_arrays(self):
        t = numpy.arange(100) * 0.001
        u = numpy.sin(2 * numpy.pi * t)
        ds = self.client.upload_dataset(u=u, y=0.5 * u, dt=0.001, name="numpy")
        self.assertEqual((ds.rows, ds.unit, ds.columns), (100, "rad", ["u", "y"]))
        got = jointlab.Client(SERVER.url, token="", numpy=True).get_dataset(ds.id)
        self.assertIsInstance(got["u"], numpy.ndarray)
        numpy.testing.assert_array_equal(got["u"], u)
        numpy.testing.assert_array_equal(got["y"], 0.5 * u)
        with self.assertRaises(ValueError):  # a 2-D array is not silently flattened
            self.client.upload_dataset(u=numpy.zeros((2, 3)), y=[0, 0], dt=0.001)
        ds.delete()

    def test_bad_uploads_raise_api_error_with_the_servers_field(self):
        e = self.assertApiError(400, "invalid_dataset", self.client.upload_dataset,
                                u=[1, 2, 3], y=[1, 2], dt=0.001)
        self.assertEqual(e.field, "y")
        self.assertIn("samples", e.message)
        e = self.assertApiError(400, "invalid_dataset", self.client.upload_dataset,
                                u=[1.0, 2.0, float("nan")], y=[1, 2, 3], dt=0.001)
        self.assertEqual(e.field, "u[2]")
        e = self.assertApiError(400, "invalid_dataset", self.client.upload_dataset,
                                u=[1, 2], y=[1, 2])
        self.assertEqual(e.field, "dt")
        e = self.assertApiError(400, "invalid_dataset", self.client.upload_dataset,
                                u=[1, 2], y=[1, 2], dt=0.001, unit="furlong")
        self.assertEqual(e.field, "unit")

    def test_upload_csv_file_and_a_bad_one(self):
        with tempfile.TemporaryDirectory() as d:
            good = os.path.join(d, "train.csv")
            with open(good, "w") as f:
                f.write("# a logger's header comment\nt,u,y\n")
                for k in range(20):
                    f.write("%g,%g,%g\n" % (k * 0.001, k * 1e-3, k * 0.9e-3))
            ds = self.client.upload_dataset_file(good, unit="m")
            self.assertEqual((ds.name, ds.unit, ds.rows, ds.columns),
                             ("train", "m", 20, ["t", "u", "y"]))
            self.assertAlmostEqual(ds.dt, 0.001)
            ds.delete()
            bad = os.path.join(d, "bad.csv")
            with open(bad, "w") as f:
                f.write("t,u,y\n0,1,2\n0.001,x,3\n")
            e = self.assertApiError(400, "invalid_dataset", self.client.upload_dataset_file, bad)
            self.assertEqual((e.line, e.column), (3, 2))
            self.assertIn("not a number", e.message)

    def test_mat_file_listed_then_uploaded_by_its_paths(self):
        mat = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..",
                           "tests", "data", "emps", "DATA_EMPS.mat")
        variables = {v["path"]: v for v in self.client.mat_variables(mat)}
        self.assertEqual(sorted(variables), ["gtau", "kp", "kv", "qg", "qm", "t", "vir"])
        self.assertEqual(variables["qm"]["shape"], [24841, 1])
        self.assertEqual(variables["qm"]["class"], "double")
        self.assertTrue(variables["qm"]["numeric"])
        ds = self.client.upload_dataset_file(mat, t="t", u="qg", y="qm", unit="m", keep=["vir"])
        self.assertEqual((ds.name, ds.unit, ds.rows, ds.columns),
                         ("DATA_EMPS", "m", 24841, ["t", "u", "y", "vir"]))
        self.assertAlmostEqual(ds.dt, 0.001)
        ds.delete()
        e = self.assertApiError(400, "invalid_dataset", self.client.upload_dataset_file, mat,
                                t="t", u="qx", y="qm")
        self.assertEqual(e.field, "u")
        self.assertIn("qg (double 24841x1)", e.message)
        with tempfile.TemporaryDirectory() as d:
            csv = os.path.join(d, "log.csv")
            with open(csv, "w") as f:
                f.write("t,u,y\n0,1,2\n")
            with self.assertRaises(ValueError):
                self.client.upload_dataset_file(csv, u="qg")
            self.assertApiError(400, "invalid_dataset", self.client.mat_variables, csv)


class JobTest(ClientTestCase):
    def test_submit_wait_with_progress_metrics_and_trajectory(self):
        job = self.client.submit(FAST, name="fast sine")
        self.assertIsInstance(job, jointlab.Job)
        self.assertIn(job.status, ("queued", "running", "succeeded"))
        seen = []
        started = time.monotonic()
        self.assertIs(job.wait(timeout=WAIT, progress=lambda j: seen.append(j.status)), job)
        self.assertLess(time.monotonic() - started, WAIT)
        self.assertEqual(job.status, "succeeded")
        self.assertEqual(seen[-1], "succeeded")
        self.assertEqual(job.name, "fast sine")

        m = job.metrics
        self.assertIsInstance(m["tracking_max_error_deg"], float)
        self.assertGreater(m["tracking_max_error_deg"], 0)
        self.assertLessEqual(m["tracking_rmse_deg"], m["tracking_max_error_deg"])
        self.assertEqual(job.result["metrics"], m)
        self.assertEqual(job.spec["reference"]["duration"], 0.5)

        names = [t["name"] for t in job.trajectories()]
        self.assertIn("run", names)
        run = job.trajectory("run")
        self.assertEqual(run.columns[:4], ["t", "r", "u", "y"])
        self.assertEqual(run.rows, 500)
        self.assertAlmostEqual(run.dt, 0.001)
        self.assertAlmostEqual(run["t"][1] - run["t"][0], 0.001)
        if numpy is not None:
            self.assertIsInstance(run["y"], numpy.ndarray)
        # The largest |r - y| is the figure in degrees.
        err = max(abs(r - y) for r, y in zip(run["r"], run["y"]))
        self.assertAlmostEqual(math.degrees(err), m["tracking_max_error_deg"], places=9)

        plain = jointlab.Client(SERVER.url, token="", numpy=False).get_job(job.id)
        self.assertIsInstance(plain.trajectory("run")["u"], list)
        job.delete()
        self.assertApiError(404, "not_found", job.refresh)

    def test_default_progress_printer(self):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            job = self.client.submit(FAST).wait(timeout=WAIT, verbose=True)
        self.assertEqual(job.status, "succeeded")
        lines = err.getvalue().strip().splitlines()
        self.assertTrue(lines, "the printer printed nothing")
        self.assertTrue(lines[-1].startswith("job %s simulate succeeded" % job.id[:8]),
                        err.getvalue())
        job.delete()

    def test_invalid_spec_raises_api_error_naming_the_path(self):
        e = self.assertApiError(400, "invalid_spec", self.client.submit,
                                {"type": "simulate", "plant": {"J_A": -1}})
        self.assertEqual(e.field, "plant.J_A")
        e = self.assertApiError(400, "invalid_spec", self.client.submit, {"type": "simulat"})
        self.assertEqual(e.field, "type")

    def test_failed_job_raises_job_failed_and_its_dataset_is_in_use(self):
        ds = self.client.upload_dataset(u=[0.0] * 20, y=[0.0] * 20, dt=0.002, name="zeros")
        job = self.client.submit({"type": "identify", "plots": False, "data": ds.as_ref()})
        with self.assertRaises(jointlab.JobFailed) as cm:
            job.wait(timeout=WAIT)
        e = cm.exception
        self.assertNotIsInstance(e, jointlab.JobCancelled)
        self.assertEqual(e.code, "invalid_argument")
        self.assertEqual(e.field, "data")
        self.assertIn("zero", e.message)
        self.assertEqual(job.status, "failed")
        self.assertEqual(job.metrics, {})
        with self.assertRaises(jointlab.JobFailed):
            job.result
        # The job refers to the dataset: deleting it is refused, unless cascading.
        conflict = self.assertApiError(409, "conflict", ds.delete)
        self.assertIn(job.id, conflict.message)
        dry = ds.delete(cascade=True, dry_run=True)
        self.assertEqual([j["id"] for j in dry["would_delete"]["jobs"]], [job.id])
        done = ds.delete(cascade=True)
        self.assertEqual(done["deleted"]["jobs"], [job.id])
        self.assertEqual(done["deleted"]["datasets"], [ds.id])

    def test_wait_timeout_then_cancel_a_running_job_then_delete(self):
        job = self.client.submit(LONG, name="long")
        self.assertTrue(wait_until(lambda: job.refresh().status == "running", 30),
                        "the job did not start: %s" % job.doc)
        with self.assertRaises(jointlab.WaitTimeout):
            job.wait(timeout=0.2)
        self.assertApiError(409, "conflict", job.delete)  # running: cancel first
        job.cancel()
        self.assertTrue(job.doc["cancel_requested"])
        with self.assertRaises(jointlab.JobCancelled) as cm:
            job.wait(timeout=WAIT)
        self.assertEqual(cm.exception.code, "cancelled")
        self.assertEqual(job.status, "cancelled")
        self.assertApiError(409, "conflict", job.cancel)  # it has ended
        self.assertIs(job.wait(raise_on_failure=False), job)
        job.delete()
        self.assertApiError(404, "not_found", self.client.get_job, job.id)

    def test_jobs_listing_and_compare(self):
        a = self.client.submit(dict(FAST, name="cmp small",
                                    reference={"kind": "sine", "duration": 0.5,
                                               "amplitude_deg": 0.2}))
        b = self.client.submit(dict(FAST, name="cmp large"))
        a.wait(timeout=WAIT)
        b.wait(timeout=WAIT)
        listed = self.client.jobs(type="simulate", name="cmp ",
                                  metrics=["tracking_rmse_deg"])
        self.assertEqual({j.id for j in listed}, {a.id, b.id})
        self.assertIn("tracking_rmse_deg", listed[0].doc["metrics"])
        self.assertEqual(len(self.client.jobs(name="cmp ", limit=1)), 1)
        # A listed job fetches its full document when its figures are read.
        self.assertEqual(listed[0].metrics, self.client.get_job(listed[0].id).metrics)

        c = self.client.compare([a.id, b], metrics=["tracking_rmse_deg", "rknn_accuracy"])
        self.assertEqual([j.id for j in c.jobs], [a.id, b.id])
        rmse = c["tracking_rmse_deg"]
        self.assertLess(rmse[0], rmse[1])  # the smaller amplitude tracks better
        self.assertTrue(all(math.isnan(v) for v in c["rknn_accuracy"]))  # not a simulate's
        self.assertIn("cmp small", str(c))
        self.assertEqual(c.to_dict()[b.id]["tracking_rmse_deg"], rmse[1])
        self.assertTrue(c.to_csv().startswith("metric,%s,%s\n" % (a.id, b.id)))
        every = self.client.compare([a, b])
        self.assertEqual(every.metrics, list(a.metrics))
        a.delete()
        b.delete()

    def test_study_submit_wait_and_table(self):
        spec = {"type": "study", "name": "py amplitudes", "base": FAST,
                "parameters": {"reference.amplitude_deg": [0.2, 0.5]},
                "objective": {"metric": "tracking_rmse_deg", "goal": "min"}}
        study = self.client.submit(spec)
        self.assertIsInstance(study, jointlab.Study)
        study.wait(timeout=WAIT)
        self.assertEqual(study.metrics["study_configurations"], 2.0)
        table = study.table()
        self.assertEqual(table["ranking"], [0, 1])
        self.assertEqual(study.best["parameters"], {"reference.amplitude_deg": 0.2})
        rows = study.rows()
        self.assertEqual([r["reference.amplitude_deg"] for r in rows], [0.2, 0.5])
        children = study.children()
        self.assertEqual(len(children), 2)
        self.assertTrue(all(j.status == "succeeded" for j in children))
        study.delete(cascade=True)


@unittest.skipUnless(HAVE_BINARY, SKIP_REASON)
class TokenTest(unittest.TestCase):
    TOKEN = "py-client-test-token-0123456789"

    @classmethod
    def setUpClass(cls):
        cls.server = Server(workers=1, token=cls.TOKEN)

    @classmethod
    def tearDownClass(cls):
        cls.server.stop()

    def test_writes_need_the_token_reads_do_not(self):
        saved = os.environ.pop("JOINTLAB_TOKEN", None)
        try:
            anonymous = jointlab.Client(self.server.url, token="")
            with self.assertRaises(jointlab.ApiError) as cm:
                anonymous.submit(FAST)
            self.assertEqual((cm.exception.status, cm.exception.code), (401, "unauthorized"))
            with self.assertRaises(jointlab.ApiError) as cm:
                anonymous.upload_dataset(u=[1, 2], y=[1, 2], dt=0.001)
            self.assertEqual(cm.exception.status, 401)
            self.assertEqual(anonymous.jobs(), [])  # reads need no token
            wrong = jointlab.Client(self.server.url, token="not-the-token")
            with self.assertRaises(jointlab.ApiError) as cm:
                wrong.submit(FAST)
            self.assertEqual(cm.exception.status, 401)
            self.assertIn("not this server's", cm.exception.message)

            job = jointlab.Client(self.server.url, token=self.TOKEN).submit(FAST)
            self.assertEqual(job.wait(timeout=WAIT).status, "succeeded")
            # From the environment, as a script on the lab machine would have it.
            os.environ["JOINTLAB_TOKEN"] = self.TOKEN
            self.assertEqual(jointlab.Client(self.server.url).get_job(job.id).delete()
                             ["deleted"]["jobs"], [job.id])
        finally:
            os.environ.pop("JOINTLAB_TOKEN", None)
            if saved is not None:
                os.environ["JOINTLAB_TOKEN"] = saved


def _venv_possible():
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("venv", "ensurepip"))


@unittest.skipUnless(HAVE_BINARY, SKIP_REASON)
@unittest.skipUnless(_venv_possible(), "this Python has no venv/ensurepip (Debian: python3-venv)")
class InstallTest(ClientTestCase):
    def test_pip_install_into_a_venv_offline(self):
        """`python3 -m venv` + `pip install clients/python` with no package index at all."""
        with tempfile.TemporaryDirectory(prefix="jointlab_venv_") as d:
            src = os.path.join(d, "src")
            shutil.copytree(SOURCE, src, ignore=shutil.ignore_patterns("__pycache__", "tests"))
            venv_dir = os.path.join(d, "venv")
            env = {k: v for k, v in os.environ.items()
                   if not k.startswith(("PYTHON", "PIP_", "VIRTUAL_ENV"))}
            env["PIP_NO_INPUT"] = "1"
            subprocess.run([sys.executable, "-m", "venv", venv_dir], check=True, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
            py = os.path.join(venv_dir, "bin", "python")
            r = subprocess.run([py, "-m", "pip", "install", "--no-index",
                                "--disable-pip-version-check", src], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
            self.assertEqual(r.returncode, 0, r.stdout.decode("utf-8", "replace"))
            code = ("import json, jointlab; c = jointlab.Client(%r, token='');"
                    "print(json.dumps([jointlab.__file__, c.health()['status']]))" % SERVER.url)
            r = subprocess.run([py, "-c", code], env=env, cwd=d, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, timeout=WAIT)
            self.assertEqual(r.returncode, 0, r.stdout.decode("utf-8", "replace"))
            where, status = json.loads(r.stdout.decode().strip().splitlines()[-1])
            self.assertTrue(where.startswith(os.path.realpath(venv_dir)) or
                            where.startswith(venv_dir), where)
            self.assertEqual(status, "ok")


if __name__ == "__main__":
    unittest.main()
