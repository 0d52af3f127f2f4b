"""The exported controller as an FMU (FMI 2.0 co-simulation), built from the exported C code.

Why from the C code: the FMU then runs the very header an ECU team compiles (one
implementation of the law, tested against Python), needs no Python inside the simulation tool
(pythonfmu's FMUs start an interpreter and import the project), and is a few kilobytes. It is
compiled here with the machine's C compiler (``cc``, or ``$CC``) for this platform
(``binaries/linux64`` on Linux x86_64), and carries its sources (the wrapper, the header and
the FMI 2.0 headers, :mod:`halfcar_tune.output.fmi2`) for any other.

Timing: every ``doStep(t, h)`` with ``h`` a whole number ``n >= 1`` of sample times runs ``n``
samples with the inputs set for ``t`` held; the outputs are the commands computed at the
samples, delivered ``max(delay_samples, 1)`` samples after the sample that read their inputs:
the scenario's computation delay (a co-simulation cannot deliver a command at the instant its
inputs are set; with ``delay_samples = 0`` the FMU is one sample late, and says so in its
description). A step that is not a whole number of samples is refused (``fmi2Error``).
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from halfcar_tune.errors import HalfcarError
from halfcar_tune.output.export import ControllerExport

__all__ = ["FMU_IDENTIFIER", "FmuUnavailable", "controller_fmu", "model_description"]

FMU_IDENTIFIER = "halfcar_controller"
"""The FMU's ``modelIdentifier`` (the name of its shared library)."""

_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


class FmuUnavailable(HalfcarError):
    """No FMU can be built here (no C compiler, or the compiler failed)."""


def _platform() -> str:
    import platform

    machine = platform.machine().lower()
    system = platform.system().lower()
    bits = "64" if machine in ("x86_64", "amd64", "aarch64", "arm64") else "32"
    if system == "linux":  # FMI 2.0 names only linux32 / linux64
        return f"linux{bits}"
    if system == "darwin":
        return "darwin64"
    return f"win{bits}"


def _library_suffix() -> str:
    import platform

    return {"darwin": ".dylib", "windows": ".dll"}.get(platform.system().lower(), ".so")


def _guid(header: str) -> str:
    return "{" + str(uuid.UUID(hashlib.sha256(header.encode()).hexdigest()[:32])) + "}"


def xml_text(text: str) -> str:
    """``text`` safe in XML 1.0: control characters (illegal there) replaced by ``?``."""
    return "".join(c if c in "\t\n\r" or (ord(c) >= 0x20 and c != "\x7f"
                                           and not 0xD800 <= ord(c) <= 0xDFFF
                                           and c not in "\ufffe\uffff") else "?"
                   for c in text)


def _xml_comment(text: str) -> str:
    out = xml_text(text)
    while "--" in out:
        out = out.replace("--", "- -")
    return out.rstrip("-")


def model_description(ex: ControllerExport, guid: str) -> str:
    """``modelDescription.xml``: inputs ``y.<sensor>`` (value references 0..ny-1), outputs
    ``u.<force>`` (ny, ny + 1), a co-simulation of identifier :data:`FMU_IDENTIFIER`."""
    from halfcar_tune import __version__

    law = ex.law
    ny = len(law.inputs)
    late = max(law.delay_samples, 1)
    desc = xml_text(f"halfcar-tune sampled controller ({ex.kind}) of scenario {ex.scenario}; "
            f"sample time {law.sample_time:.17g} s; commands delivered {late} sample(s) "
            f"after their inputs (the scenario declares {law.delay_samples}); clip at "
            f"{law.max_force[0]:g} / {law.max_force[1]:g} N with anti-windup")
    rows = []
    for i, (name, unit) in enumerate(zip(law.inputs, law.input_units, strict=True)):
        rows.append(f'    <ScalarVariable name={quoteattr("y." + name)} valueReference="{i}" '
                    f'causality="input" variability="continuous" '
                    f'description={quoteattr(f"sensor {name} [{unit}]")}>'
                    '<Real start="0"/></ScalarVariable>')
    for j, (name, unit) in enumerate(zip(law.outputs, law.output_units, strict=True)):
        rows.append(f'    <ScalarVariable name={quoteattr("u." + name)} '
                    f'valueReference="{ny + j}" causality="output" variability="discrete" '
                    f'initial="exact" description={quoteattr(f"force command {name} [{unit}]")}'
                    '><Real start="0"/></ScalarVariable>')
    outs = "".join(f'<Unknown index="{ny + j + 1}"/>' for j in range(len(law.outputs)))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName={quoteattr("halfcar_tune_" + ex.kind)}
  guid={quoteattr(guid)} description={quoteattr(desc)}
  generationTool={quoteattr("halfcar-tune " + __version__)} variableNamingConvention="structured"
  numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{FMU_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true">
    <SourceFiles><File name="fmu.c"/></SourceFiles>
  </CoSimulation>
  <DefaultExperiment startTime="0" stepSize="{law.sample_time:.17g}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>{outs}</Outputs>
  </ModelStructure>
</fmiModelDescription>
<!-- {escape(_xml_comment("scenario " + ex.scenario + ", model digest " + ex.digest))} -->
"""


def wrapper_source(ex: ControllerExport, *, prefix: str, guid: str) -> str:
    """The FMI 2.0 co-simulation wrapper around ``controller.h`` (module docstring)."""
    law = ex.law
    ny = len(law.inputs)
    late = max(law.delay_samples, 1)
    P = prefix.upper()
    return f"""/* FMI 2.0 co-simulation wrapper of controller.h, generated by halfcar-tune. */
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "fmi2Functions.h"
#include "controller.h"

#define NY {ny}
#define NU {P}_NU
#define LATE {late}
#define GUID "{guid}"
#define SAMPLE_TIME {law.sample_time:.17g} /* [s], in double whatever the header's type */

typedef struct {{
    {prefix}_state s;
    {prefix}_real y[NY];
    double out[LATE][NU];   /* out[0]: delivered now; out[LATE - 1]: the newest command */
    double time;
    fmi2CallbackFunctions cb;
    char name[64];
}} Instance;

static void logmsg(Instance *c, fmi2Status st, const char *msg)
{{
    if (c && c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, st, "error", msg);
}}

const char *fmi2GetTypesPlatform(void) {{ return fmi2TypesPlatform; }}
const char *fmi2GetVersion(void) {{ return fmi2Version; }}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{{ (void)c; (void)on; (void)n; (void)cat; return fmi2OK; }}

static void reset(Instance *c)
{{
    int i, j;
    {prefix}_init(&c->s);
    for (i = 0; i < NY; ++i) c->y[i] = 0;
    for (i = 0; i < LATE; ++i) for (j = 0; j < NU; ++j) c->out[i][j] = 0.0;
    c->time = 0.0;
}}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging)
{{
    Instance *c;
    (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, GUID) != 0) return NULL;
    c = (Instance *)calloc(1, sizeof(Instance));
    if (c == NULL) return NULL;
    if (cb) c->cb = *cb;
    if (name) {{ strncpy(c->name, name, sizeof c->name - 1); c->name[sizeof c->name - 1] = 0; }}
    reset(c);
    return c;
}}

void fmi2FreeInstance(fmi2Component c) {{ free(c); }}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop)
{{
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Instance *)c)->time = start;
    return fmi2OK;
}}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2Terminate(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2Reset(fmi2Component c) {{ reset((Instance *)c); return fmi2OK; }}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{{
    Instance *x = (Instance *)c;
    size_t i;
    for (i = 0; i < n; ++i) {{
        if (vr[i] < NY) v[i] = x->y[vr[i]];
        else if (vr[i] < NY + NU) v[i] = x->out[0][vr[i] - NY];
        else {{ logmsg(x, fmi2Error, "unknown value reference"); return fmi2Error; }}
    }}
    return fmi2OK;
}}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{{
    Instance *x = (Instance *)c;
    size_t i;
    for (i = 0; i < n; ++i) {{
        if (vr[i] >= NY) {{ logmsg(x, fmi2Error, "only inputs can be set"); return fmi2Error; }}
        x->y[vr[i]] = ({prefix}_real)v[i];
    }}
    return fmi2OK;
}}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{{
    Instance *x = (Instance *)c;
    double ratio = h / SAMPLE_TIME;
    long n = lround(ratio), k;
    int i, j;
    (void)noSetPrior;
    if (n < 1 || fabs(ratio - (double)n) > 1e-6) {{
        logmsg(x, fmi2Error, "the communication step must be a whole number of sample times");
        return fmi2Error;
    }}
    for (k = 0; k < n; ++k) {{
        {prefix}_real u[NU];
        {prefix}_step(&x->s, x->y, u);
        for (i = 0; i + 1 < LATE; ++i) for (j = 0; j < NU; ++j) x->out[i][j] = x->out[i + 1][j];
        for (j = 0; j < NU; ++j) x->out[LATE - 1][j] = (double)u[j];
    }}
    x->time = t + h;
    return fmi2OK;
}}

fmi2Status fmi2CancelStep(fmi2Component c) {{ (void)c; return fmi2Error; }}

/* Not supported by this FMU (not declared in its model description). */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[])
{{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[])
{{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[])
{{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[])
{{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[])
{{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[])
{{ (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{{ (void)c; (void)s; return fmi2Error; }}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{{ (void)c; (void)s; return fmi2Error; }}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{{ (void)c; (void)s; return fmi2Error; }}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{{ (void)c; (void)s; (void)n; return fmi2Error; }}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{{ (void)c; (void)s; (void)b; (void)n; return fmi2Error; }}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{{ (void)c; (void)b; (void)n; (void)s; return fmi2Error; }}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[])
{{ (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error; }}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{{ (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error; }}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[])
{{ (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error; }}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{{ (void)c; (void)k; (void)v; return fmi2Discard; }}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{{ Instance *x = (Instance *)c; if (k == fmi2LastSuccessfulTime) {{ *v = x->time; return fmi2OK; }}
   return fmi2Discard; }}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{{ (void)c; (void)k; (void)v; return fmi2Discard; }}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{{ (void)c; (void)k; (void)v; return fmi2Discard; }}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{{ (void)c; (void)k; (void)v; return fmi2Discard; }}
"""


def _compiler() -> list[str]:
    """The C compiler's command: ``$CC`` (split as a shell would: ``ccache gcc``), or
    ``cc``, or ``gcc``."""
    import shlex

    env = os.environ.get("CC", "").strip()
    if env:
        try:
            return shlex.split(env)
        except ValueError:
            raise FmuUnavailable(f"$CC is not a command line ({env!r})") from None
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise FmuUnavailable("no C compiler (cc, gcc or $CC) on this machine")
    return [cc]


def controller_fmu(ex: ControllerExport, header: str, *, prefix: str = "lqg",
                   comment: str = "") -> bytes:
    """The bytes of ``controller.fmu`` for ``ex`` (module docstring), around ``header`` (the
    exported ``controller.h``, whose C names start ``prefix``); ``comment`` (the header's
    metadata text) is its documentation page.

    Raises
    ------
    FmuUnavailable
        No C compiler, or it failed (its first error line is in the message).
    """
    guid = _guid(header)
    wrapper = wrapper_source(ex, prefix=prefix, guid=guid)
    fmi = Path(__file__).with_name("fmi2")
    cc = _compiler()
    plat = _platform()
    with tempfile.TemporaryDirectory(prefix="halfcar-fmu-") as tmp:
        d = Path(tmp)
        (d / "controller.h").write_text(header, encoding="utf-8")
        (d / "fmu.c").write_text(wrapper, encoding="utf-8")
        lib = d / f"{FMU_IDENTIFIER}{_library_suffix()}"
        cmd = [*cc, "-std=c99", "-O2", "-shared", "-fPIC", "-I", str(fmi), "-I", str(d),
               "-o", str(lib), str(d / "fmu.c"), "-lm"]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise FmuUnavailable(f"the C compiler {cc[0]} did not run ({exc})") from None
        if r.returncode != 0:
            first = (r.stderr.strip().splitlines() or ["no message"])[0]
            raise FmuUnavailable(f"the C compiler failed: {first}")
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description(ex, guid))
            z.write(lib, f"binaries/{plat}/{lib.name}")
            z.writestr("sources/fmu.c", wrapper)
            z.writestr("sources/controller.h", header)
            for h in _HEADERS:
                z.write(fmi / h, f"sources/{h}")
            z.writestr("documentation/index.html",
                       "<html><body><pre>" + escape(comment) + "</pre></body></html>")
    return buf.getvalue()
