/* The writer process's packed hand-off in C: a single env's step (or an episode's begin) placed in
 * the frame ring and published in the step log in one call, as `writer_process.WriterProcess` does
 * it in Python (`frame_ring.RingWriter.put`, `step_log.LogWriter.step` and `.begin`), with the same
 * bytes in the same places. The Python path stays, for a build without a compiler and for every
 * message this does not take; tests/test_packed_handoff.py checks that both write alike.
 *
 * Why C: the recorder's calls are most of what recording costs a random policy's 5-step episodes,
 * and in Python a packed 224x224 step cost the stepping side 18-19 us between env steps and a begin
 * 67-70; here 11.4 and 47.5 (most of them the frame's copy and the begin's pickled fields), and
 * such episodes are recorded at +6.0-7.0% over the bare env loop against +9.6-11.7% (bench/README.md,
 * 2026-12-25). Frames are copied with non-temporal stores: they go to memory for the child to read
 * instead of filling this core's cache, where the env keeps its scene.
 *
 * Every call is all or nothing: it returns False, and changes nothing, when the step is not one it
 * packs (its frames or records not as `step_log.packable` wants them, a field out of its range) or
 * the ring or the log has no room now; the caller then takes the Python path, which waits for room,
 * pickles the message or raises the error `struct` raises. Only x86-64 builds it (the log's order of
 * stores is TSO's, `step_log.ORDERED`). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#if defined(__x86_64__) && defined(__GNUC__)  /* (gcc and clang: their __atomic builtins) */
#include <stdint.h>
#include <string.h>
#include <math.h>
#include <emmintrin.h>

/* step_log's layout: keep equal to its SLOTS, SLOT_BYTES, STEP, BEGIN, K_STEP and K_BEGIN */
#define SLOTS 4096
#define SLOT_BYTES 256
#define STEP_BYTES 185
#define END_BYTES (SLOT_BYTES - STEP_BYTES)
#define K_STEP 1
#define K_BEGIN 4
#define N_BREAKDOWN 6
/* frame_ring's: its _ALIGN and control words (the child's read position and replies, then the
 * stepping side's head and floor) */
#define ALIGN 64
#define RELEASED 0
#define HEAD 2
#define FLOOR 3

static PyObject *ndarray_type;
static PyObject *s_rgb, *s_goal, *s_intrinsic_inputs, *s_reward_breakdown, *s_position;
static PyObject *s_fields[14];  /* StepRecord's fields in STEP's order, position's place empty */
static PyObject *s_breakdown[N_BREAKDOWN];  /* rewards.BREAKDOWN_KEYS */
static const char *field_names[14] = {"step", NULL, "rotation", "horizon", "last_action_success", "target_visible",
                                      "target_seen", "cell", "cell_visits", "cells_visited", "n_grid", "path_length",
                                      "geodesic_distance", "reward"};

typedef struct {
    Py_buffer ring, log;
    uint64_t capacity;
    volatile uint64_t *ring_control, *log_control;
} Maps;

/* The ring's and the log's memory for one call (`rgb`, the frame's buffer, released on failure) */
static int get_maps(Maps *m, PyObject *ring, PyObject *log, Py_buffer *rgb) {
    if (PyObject_GetBuffer(ring, &m->ring, PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(rgb);
        return -1;
    }
    if (PyObject_GetBuffer(log, &m->log, PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&m->ring);
        PyBuffer_Release(rgb);
        return -1;
    }
    m->capacity = (uint64_t)(m->ring.len - 64);  /* the ring, then its 64 bytes of control words */
    m->ring_control = (volatile uint64_t *)((char *)m->ring.buf + m->capacity);
    m->log_control = (volatile uint64_t *)((char *)m->log.buf + (Py_ssize_t)SLOTS * SLOT_BYTES);
    return 0;
}

/* The ring's new head and floor kept, and the log's slot `log_head` published after every store
 * before it (the frames' streamed ones too) */
static void publish(Maps *m, uint64_t head, uint64_t floor, uint64_t log_head) {
    m->ring_control[HEAD] = head;
    m->ring_control[FLOOR] = floor;
    _mm_sfence();
    __atomic_store_n(&m->log_control[0], log_head + 1, __ATOMIC_RELEASE);
}

static PyObject *release(Maps *m, Py_buffer *rgb, PyObject *result) {
    PyBuffer_Release(&m->ring);
    PyBuffer_Release(&m->log);
    PyBuffer_Release(rgb);
    return Py_NewRef(result);
}

/* `RingWriter._room` on copies of its words: the offset of `size` bytes after `*head`, or -1 */
static int64_t room(const Maps *m, uint64_t *head, uint64_t *floor, uint64_t size) {
    uint64_t cap = m->capacity, start = *head;
    uint64_t released = __atomic_load_n(&m->ring_control[RELEASED], __ATOMIC_ACQUIRE);
    if (released < *floor)
        released = *floor;
    int empty = start == released;
    if (start % cap && (empty || start % cap + size > cap)) {
        start += cap - start % cap;
        if (empty)
            *floor = released = start;
    }
    if (start + size - released > cap)
        return -1;
    *head = start + size;
    return (int64_t)(start % cap);
}

static uint64_t aligned(uint64_t n) { return (n + ALIGN - 1) / ALIGN * ALIGN; }

/* `n` bytes to `dst` (64-byte aligned) by non-temporal stores */
static void stream_copy(char *dst, const char *src, size_t n) {
    size_t i = 0;
    for (; i + 64 <= n; i += 64) {
        __m128i a = _mm_loadu_si128((const __m128i *)(src + i));
        __m128i b = _mm_loadu_si128((const __m128i *)(src + i + 16));
        __m128i c = _mm_loadu_si128((const __m128i *)(src + i + 32));
        __m128i d = _mm_loadu_si128((const __m128i *)(src + i + 48));
        _mm_stream_si128((__m128i *)(dst + i), a);
        _mm_stream_si128((__m128i *)(dst + i + 16), b);
        _mm_stream_si128((__m128i *)(dst + i + 32), c);
        _mm_stream_si128((__m128i *)(dst + i + 48), d);
    }
    if (i < n)
        memcpy(dst + i, src + i, n - i);
}

/* The observation's rgb frame as a buffer if the step is packable (`step_log.packable` for an
 * episode whose frames are rgb alone, `shape` and format `format`); else 0 with no error set */
static int packable(PyObject *obs, PyObject *rec, PyObject *shape, PyObject *format, Py_buffer *rgb) {
    if (!PyDict_CheckExact(obs) || PyDict_GET_SIZE(obs) != 2)
        return 0;
    PyObject *goal = PyDict_GetItemWithError(obs, s_goal);
    PyObject *frame = PyDict_GetItemWithError(obs, s_rgb);
    if (goal == NULL || frame == NULL || !PyLong_CheckExact(goal) || (PyObject *)Py_TYPE(frame) != ndarray_type)
        goto no;
    PyObject *inputs = PyObject_GetAttr(rec, s_intrinsic_inputs);
    if (inputs == NULL)
        goto no;
    Py_DECREF(inputs);
    if (inputs != Py_None)
        return 0;
    PyObject *breakdown = PyObject_GetAttr(rec, s_reward_breakdown);
    if (breakdown == NULL)
        goto no;
    Py_ssize_t n = PyDict_Check(breakdown) ? PyDict_GET_SIZE(breakdown) : -1;
    Py_DECREF(breakdown);
    if (n != N_BREAKDOWN)
        return 0;
    const char *want = PyTuple_Check(shape) && PyUnicode_Check(format) ? PyUnicode_AsUTF8(format) : NULL;
    if (want == NULL || PyObject_GetBuffer(frame, rgb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto no;
    Py_ssize_t ndim = PyTuple_GET_SIZE(shape);
    int same = rgb->ndim == ndim && rgb->format != NULL && strcmp(rgb->format, want) == 0;
    for (Py_ssize_t i = 0; same && i < ndim; i++)
        same = rgb->shape[i] == PyLong_AsSsize_t(PyTuple_GET_ITEM(shape, i));
    if (same)
        return 1;
    PyBuffer_Release(rgb);
no:
    PyErr_Clear();
    return 0;
}

static int put_i32(char *at, PyObject *value) {
    long long v = PyLong_AsLongLong(value);  /* (an index, as struct takes it; floats refused) */
    if ((v == -1 && PyErr_Occurred()) || v < INT32_MIN || v > INT32_MAX)
        return -1;
    int32_t x = (int32_t)v;
    memcpy(at, &x, 4);
    return 0;
}

static int put_f64(char *at, PyObject *value) {
    double v = PyFloat_AsDouble(value);
    if (v == -1.0 && PyErr_Occurred())
        return -1;
    memcpy(at, &v, 8);
    return 0;
}

static int put_bool(char *at, PyObject *value) {
    int v = PyObject_IsTrue(value);
    if (v < 0)
        return -1;
    *at = (char)v;
    return 0;
}

/* STEP's StepRecord part (from `step` to the breakdown), 136 bytes from STEP's offset 49 */
static int pack_record(char *out, PyObject *rec) {
    static const int offset[14] = {0, 4, 28, 36, 44, 45, 46, 47, 51, 55, 59, 63, 71, 79};  /* field_names' */
    int ok = 0;
    PyObject *position = PyObject_GetAttr(rec, s_position);
    if (position == NULL)
        return -1;
    if (PyTuple_CheckExact(position) && PyTuple_GET_SIZE(position) == 3) {
        for (int i = 0; i < 3 && ok == 0; i++)
            ok = put_f64(out + 4 + 8 * i, PyTuple_GET_ITEM(position, i));
    } else {
        ok = -1;
    }
    Py_DECREF(position);
    for (int i = 0; i < 14 && ok == 0; i++) {
        if (s_fields[i] == NULL)
            continue;
        PyObject *v = PyObject_GetAttr(rec, s_fields[i]);
        if (v == NULL)
            return -1;
        if (i == 0 || (i >= 7 && i <= 10))
            ok = put_i32(out + offset[i], v);
        else if (i >= 4 && i <= 6)
            ok = put_bool(out + offset[i], v);
        else if (i == 12 && v == Py_None) {
            double nan = NAN;
            memcpy(out + offset[i], &nan, 8);
        } else
            ok = put_f64(out + offset[i], v);
        Py_DECREF(v);
    }
    if (ok < 0)
        return -1;
    PyObject *breakdown = PyObject_GetAttr(rec, s_reward_breakdown);
    if (breakdown == NULL)
        return -1;
    for (int i = 0; i < N_BREAKDOWN && ok == 0; i++) {
        PyObject *v = PyDict_GetItemWithError(breakdown, s_breakdown[i]);  /* borrowed */
        ok = v == NULL ? -1 : put_f64(out + 87 + 8 * i, v);  /* after `reward` */
    }
    Py_DECREF(breakdown);
    return ok;
}

static void put_u64(char *at, uint64_t v) { memcpy(at, &v, 8); }

/* step(ring_map, log_map, episode, action, obs, record, tail, shape, format) -> bool:
 * `LogWriter.step` of a packed step whose frames are rgb alone, its frame put in the ring first */
static PyObject *step(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "step takes 9 arguments");
        return NULL;
    }
    PyObject *tail = args[6];
    if (!PyBytes_CheckExact(tail) || PyBytes_GET_SIZE(tail) > END_BYTES)
        Py_RETURN_FALSE;
    Py_buffer rgb;
    if (!packable(args[4], args[5], args[7], args[8], &rgb))
        Py_RETURN_FALSE;
    char slot[SLOT_BYTES];
    long long episode = PyLong_AsLongLong(args[2]), action = PyLong_AsLongLong(args[3]);
    long long goal = PyLong_AsLongLong(PyDict_GetItem(args[4], s_goal));  /* (packable: there, an int) */
    if (PyErr_Occurred() || episode < 0 || episode > UINT32_MAX || action < INT32_MIN || action > INT32_MAX ||
            pack_record(slot + 49, args[5]) < 0) {
        PyBuffer_Release(&rgb);
        PyErr_Clear();
        Py_RETURN_FALSE;
    }
    Maps m;
    if (get_maps(&m, args[0], args[1], &rgb) < 0)
        return NULL;
    PyObject *result = Py_False;
    uint64_t log_head = m.log_control[0];  /* (this side's word) */
    uint64_t head = m.ring_control[HEAD], floor = m.ring_control[FLOOR];
    int64_t at;
    if (log_head - __atomic_load_n(&m.log_control[1], __ATOMIC_ACQUIRE) < SLOTS &&
            (at = room(&m, &head, &floor, aligned((uint64_t)rgb.len))) >= 0) {
        stream_copy((char *)m.ring.buf + at, rgb.buf, (size_t)rgb.len);
        uint32_t ep = (uint32_t)episode;
        int32_t act = (int32_t)action;
        int64_t g = (int64_t)goal;
        slot[0] = K_STEP;
        memcpy(slot + 1, &ep, 4);
        memcpy(slot + 5, &act, 4);
        memcpy(slot + 9, &g, 8);
        put_u64(slot + 17, (uint64_t)at);
        put_u64(slot + 25, head);
        put_u64(slot + 33, 0);
        put_u64(slot + 41, 0);
        Py_ssize_t n = PyBytes_GET_SIZE(tail);
        slot[STEP_BYTES - 1] = (char)n;
        memcpy(slot + STEP_BYTES, PyBytes_AS_STRING(tail), (size_t)n);
        memcpy((char *)m.log.buf + (log_head % SLOTS) * SLOT_BYTES, slot, STEP_BYTES + (size_t)n);
        publish(&m, head, floor, log_head);
        result = Py_True;
    }
    return release(&m, &rgb, result);
}

/* begin(ring_map, log_map, episode, obs, first, fields, shape, format) -> bool: `LogWriter.begin` of
 * an episode whose frames are rgb alone, its first frame and its pickled `fields` put in the ring */
static PyObject *begin(PyObject *Py_UNUSED(self), PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "begin takes 8 arguments");
        return NULL;
    }
    PyObject *fields = args[5];
    long long episode = PyLong_AsLongLong(args[2]);
    if (episode < 0 || episode > UINT32_MAX || !PyBytes_CheckExact(fields)) {
        PyErr_Clear();
        Py_RETURN_FALSE;
    }
    Py_buffer rgb;
    if (!packable(args[3], args[4], args[6], args[7], &rgb))
        Py_RETURN_FALSE;
    Maps m;
    if (get_maps(&m, args[0], args[1], &rgb) < 0)
        return NULL;
    PyObject *result = Py_False;
    uint64_t n = (uint64_t)PyBytes_GET_SIZE(fields);
    uint64_t log_head = m.log_control[0];
    uint64_t head = m.ring_control[HEAD], floor = m.ring_control[FLOOR];
    int64_t frame_at, fields_at = -1;
    uint64_t frame_end = 0;
    if (n * 4 <= m.capacity && log_head - __atomic_load_n(&m.log_control[1], __ATOMIC_ACQUIRE) < SLOTS &&
            (frame_at = room(&m, &head, &floor, aligned((uint64_t)rgb.len))) >= 0) {
        frame_end = head;
        fields_at = room(&m, &head, &floor, aligned(n));
    }
    if (fields_at >= 0) {
        stream_copy((char *)m.ring.buf + frame_at, rgb.buf, (size_t)rgb.len);
        memcpy((char *)m.ring.buf + fields_at, PyBytes_AS_STRING(fields), (size_t)n);
        char slot[61];
        uint32_t ep = (uint32_t)episode;
        slot[0] = K_BEGIN;
        memcpy(slot + 1, &ep, 4);
        put_u64(slot + 5, (uint64_t)frame_at);
        put_u64(slot + 13, frame_end);
        put_u64(slot + 21, 0);
        put_u64(slot + 29, 0);
        put_u64(slot + 37, (uint64_t)fields_at);
        put_u64(slot + 45, n);
        put_u64(slot + 53, head);
        memcpy((char *)m.log.buf + (log_head % SLOTS) * SLOT_BYTES, slot, sizeof slot);
        publish(&m, head, floor, log_head);
        result = Py_True;
    }
    return release(&m, &rgb, result);
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "A packed step handed over: True, or False and nothing done."},
    {"begin", (PyCFunction)(void (*)(void))begin, METH_FASTCALL,
     "A packed begin handed over: True, or False and nothing done."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "packed_handoff", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_packed_handoff(void) {
    PyObject *numpy = PyImport_ImportModule("numpy");
    if (numpy == NULL)
        return NULL;
    ndarray_type = PyObject_GetAttrString(numpy, "ndarray");
    Py_DECREF(numpy);
    if (ndarray_type == NULL)
        return NULL;
    s_rgb = PyUnicode_InternFromString("rgb");
    s_goal = PyUnicode_InternFromString("goal");
    s_intrinsic_inputs = PyUnicode_InternFromString("intrinsic_inputs");
    s_reward_breakdown = PyUnicode_InternFromString("reward_breakdown");
    s_position = PyUnicode_InternFromString("position");
    for (int i = 0; i < 14; i++)
        s_fields[i] = field_names[i] ? PyUnicode_InternFromString(field_names[i]) : NULL;
    PyObject *rewards = PyImport_ImportModule("objnav_data.env.rewards");  /* STEP's breakdown, in its order */
    if (rewards == NULL)
        return NULL;
    PyObject *keys = PyObject_GetAttrString(rewards, "BREAKDOWN_KEYS");
    Py_DECREF(rewards);
    if (keys == NULL)
        return NULL;
    if (!PyTuple_Check(keys) || PyTuple_GET_SIZE(keys) != N_BREAKDOWN) {
        Py_DECREF(keys);
        PyErr_SetString(PyExc_ImportError, "the packed hand-off's reward breakdown is not rewards.BREAKDOWN_KEYS");
        return NULL;
    }
    for (int i = 0; i < N_BREAKDOWN; i++) {
        s_breakdown[i] = PyTuple_GET_ITEM(keys, i);
        Py_INCREF(s_breakdown[i]);
    }
    Py_DECREF(keys);
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && (PyModule_AddIntConstant(m, "SLOTS", SLOTS) < 0 ||
                      PyModule_AddIntConstant(m, "SLOT_BYTES", SLOT_BYTES) < 0 ||
                      PyModule_AddIntConstant(m, "STEP_BYTES", STEP_BYTES) < 0 ||
                      PyModule_AddIntConstant(m, "ALIGN", ALIGN) < 0)) {
        Py_DECREF(m);
        return NULL;
    }
    return m;  /* (its layout checked against step_log's and frame_ring's: tests/test_packed_handoff.py) */
}

#else  /* another CPU, or compiler: the Python path alone (`step_log.ORDERED` is x86-64's too) */
PyMODINIT_FUNC PyInit_packed_handoff(void) {
    PyErr_SetString(PyExc_ImportError, "the packed hand-off is built for x86-64 (gcc or clang) only");
    return NULL;
}
#endif
