/*
 * zw_codec.c - bounds-checked encoders/decoders for the Zenoh 1.x wire format.
 * Every read goes through zw_reader_t and every write through zw_writer_t,
 * which refuse to step outside their buffer.
 */
#include "zw_codec.h"

#include "zw_sha3.h"

#include <string.h>

/* ------------------------------------------------------------- primitives */

zw_result_t zw_r_u8(zw_reader_t *r, uint8_t *v) {
    if (r->pos >= r->len) {
        return ZW_ERR_TRUNCATED;
    }
    *v = r->p[r->pos++];
    return ZW_OK;
}

zw_result_t zw_r_peek(const zw_reader_t *r, uint8_t *v) {
    if (r->pos >= r->len) {
        return ZW_ERR_TRUNCATED;
    }
    *v = r->p[r->pos];
    return ZW_OK;
}

zw_result_t zw_r_zint(zw_reader_t *r, uint64_t max, uint64_t *v) {
    uint64_t acc = 0;
    for (unsigned i = 0; i < 9u; i++) {
        uint8_t b;
        ZW_RETURN_IF_ERR(zw_r_u8(r, &b));
        if (i == 8u) { /* 9th byte: all 8 bits are value bits */
            acc |= (uint64_t)b << 56;
            break;
        }
        acc |= (uint64_t)(b & 0x7Fu) << (7u * i);
        if ((b & 0x80u) == 0u) {
            break;
        }
    }
    if (acc > max) {
        return ZW_ERR_MALFORMED;
    }
    *v = acc;
    return ZW_OK;
}

zw_result_t zw_r_zint32(zw_reader_t *r, uint32_t max, uint32_t *v) {
    uint64_t x;
    ZW_RETURN_IF_ERR(zw_r_zint(r, max, &x));
    *v = (uint32_t)x;
    return ZW_OK;
}

zw_result_t zw_r_take(zw_reader_t *r, size_t n, const uint8_t **out) {
    if (n > zw_r_left(r)) {
        return ZW_ERR_TRUNCATED;
    }
    *out = r->p + r->pos;
    r->pos += n;
    return ZW_OK;
}

zw_result_t zw_r_bytes(zw_reader_t *r, uint64_t max, const uint8_t **out, size_t *n) {
    uint64_t len;
    ZW_RETURN_IF_ERR(zw_r_zint(r, max, &len));
    if (len > (uint64_t)zw_r_left(r)) {
        return ZW_ERR_TRUNCATED;
    }
    *n = (size_t)len;
    return zw_r_take(r, (size_t)len, out);
}

zw_result_t zw_r_ext(zw_reader_t *r, zw_ext_t *ext, bool *more) {
    uint8_t h;
    ZW_RETURN_IF_ERR(zw_r_u8(r, &h));
    ext->header = (uint8_t)(h & 0x7Fu);
    ext->value = 0;
    ext->body = NULL;
    ext->body_len = 0;
    *more = (h & ZW_EXT_MORE) != 0u;
    switch (ZW_EXT_ENC(h)) {
    case ZW_EXT_UNIT:
        return ZW_OK;
    case ZW_EXT_Z64:
        return zw_r_zint(r, UINT64_MAX, &ext->value);
    case ZW_EXT_ZBUF:
        return zw_r_bytes(r, UINT32_MAX, &ext->body, &ext->body_len);
    default:
        return ZW_ERR_MALFORMED;
    }
}

/* Mandatory extensions a client can safely read and ignore: FRAME QoS 0x31,
 * node id 0x33, the undeclaration wire expression 0x5F. */
static bool mandatory_ignorable(uint8_t identity) {
    return identity == 0x31u || identity == 0x33u || identity == 0x5Fu;
}

zw_result_t zw_r_skip_exts(zw_reader_t *r) {
    bool more = true;
    bool unsupported = false;
    while (more) {
        zw_ext_t e;
        ZW_RETURN_IF_ERR(zw_r_ext(r, &e, &more));
        if ((e.header & ZW_EXT_M) != 0u && !mandatory_ignorable(e.header)) {
            unsupported = true;
        }
    }
    return unsupported ? ZW_ERR_UNSUPPORTED : ZW_OK;
}

/* Keep a decode going past ZW_ERR_UNSUPPORTED but remember it. */
#define ZW_SOFT(expr, flag)                              \
    do {                                                 \
        zw_result_t zw_s_ = (expr);                      \
        if (zw_s_ == ZW_ERR_UNSUPPORTED) {               \
            (flag) = true;                               \
        } else if (zw_s_ < 0) {                          \
            return zw_s_;                                \
        }                                                \
    } while (0)

zw_result_t zw_w_u8(zw_writer_t *w, uint8_t v) {
    if (w->len >= w->cap) {
        return ZW_ERR_OVERFLOW;
    }
    w->p[w->len++] = v;
    return ZW_OK;
}

size_t zw_zint_len(uint64_t v) {
    size_t n = 1;
    while (v >= 0x80u && n < 9u) {
        v >>= 7;
        n++;
    }
    return n;
}

zw_result_t zw_w_zint(zw_writer_t *w, uint64_t v) {
    size_t n = zw_zint_len(v);
    if (n > w->cap - w->len) {
        return ZW_ERR_OVERFLOW;
    }
    for (size_t i = 0; i + 1u < n; i++) {
        w->p[w->len++] = (uint8_t)((v & 0x7Fu) | 0x80u);
        v >>= 7;
    }
    w->p[w->len++] = (uint8_t)(v & 0xFFu);
    return ZW_OK;
}

zw_result_t zw_w_raw(zw_writer_t *w, const void *p, size_t n) {
    if (n > w->cap - w->len) {
        return ZW_ERR_OVERFLOW;
    }
    if (n > 0u) {
        memcpy(w->p + w->len, p, n);
    }
    w->len += n;
    return ZW_OK;
}

zw_result_t zw_w_bytes(zw_writer_t *w, const void *p, size_t n) {
    ZW_RETURN_IF_ERR(zw_w_zint(w, n));
    return zw_w_raw(w, p, n);
}

/* ------------------------------------------------------------- handshake */

/* Auth: transport extension 0x3, a ZBuf of sub-extensions; usrpwd is sub-extension 0x2. */
#define ZW_EXT_AUTH 0x43u
#define ZW_AUTH_USRPWD 0x02u

zw_result_t zw_enc_init_syn(zw_writer_t *w, const uint8_t *zid, size_t zid_len,
                            uint16_t batch_size, bool auth) {
    if (zid_len < 1u || zid_len > 16u) {
        return ZW_ERR_ARG;
    }
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(ZW_T_INIT | ZW_F6 | ZW_FZ)));
    ZW_RETURN_IF_ERR(zw_w_u8(w, ZW_PROTO_VERSION));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(((zid_len - 1u) << 4) | ZW_WHATAMI_CLIENT)));
    ZW_RETURN_IF_ERR(zw_w_raw(w, zid, zid_len));
    ZW_RETURN_IF_ERR(zw_w_u8(w, 0x0Au)); /* frame SN 32 bit, request id 32 bit */
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(batch_size & 0xFFu)));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(batch_size >> 8)));
    ZW_RETURN_IF_ERR(zw_w_u8(w, 0x81u)); /* QoS, unit, more extensions follow */
    if (auth) {
        const uint8_t usrpwd = ZW_AUTH_USRPWD; /* unit: "I can do usrpwd" */
        ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(ZW_EXT_AUTH | ZW_EXT_MORE)));
        ZW_RETURN_IF_ERR(zw_w_bytes(w, &usrpwd, 1u));
    }
    ZW_RETURN_IF_ERR(zw_w_u8(w, 0x27u)); /* patch level, z64, last extension */
    return zw_w_zint(w, 1u);
}

zw_result_t zw_dec_auth_ext(const uint8_t *body, size_t len, bool *has_nonce, uint64_t *nonce) {
    zw_reader_t r = zw_reader(body, len);
    bool more = len > 0u;
    *has_nonce = false;
    while (more) {
        zw_ext_t e;
        ZW_RETURN_IF_ERR(zw_r_ext(&r, &e, &more));
        if ((e.header & 0x0Fu) == (ZW_AUTH_USRPWD & 0x0Fu) && ZW_EXT_ENC(e.header) == ZW_EXT_Z64) {
            *has_nonce = true;
            *nonce = e.value;
        }
    }
    return ZW_OK;
}

static zw_result_t dec_zid_nibble(zw_reader_t *r, uint8_t flags, uint8_t *zid, uint8_t *zid_len) {
    const uint8_t *p;
    size_t n = (size_t)(flags >> 4) + 1u;
    ZW_RETURN_IF_ERR(zw_r_take(r, n, &p));
    memcpy(zid, p, n);
    *zid_len = (uint8_t)n;
    return ZW_OK;
}

/* What InitSyn and InitAck share: the header (A set in an ack, clear in a syn), version, whatami,
 * zid and, with S, resolution and batch size. */
typedef struct {
    uint8_t h;
    uint8_t *version;
    uint8_t *whatami;
    uint8_t *zid;
    uint8_t *zid_len;
    uint8_t *resolution;
    uint16_t *batch_size;
} init_head_t;

static zw_result_t dec_init_head(zw_reader_t *r, bool ack, init_head_t *o) {
    uint8_t flags;
    ZW_RETURN_IF_ERR(zw_r_u8(r, &o->h));
    if (ZW_MID(o->h) != ZW_T_INIT || ((o->h & ZW_F5) != 0u) != ack) {
        return ZW_ERR_PROTOCOL;
    }
    ZW_RETURN_IF_ERR(zw_r_u8(r, o->version));
    ZW_RETURN_IF_ERR(zw_r_u8(r, &flags));
    *o->whatami = (uint8_t)(flags & 0x03u);
    if (*o->whatami == 0x03u) {
        return ZW_ERR_MALFORMED;
    }
    ZW_RETURN_IF_ERR(dec_zid_nibble(r, flags, o->zid, o->zid_len));
    *o->resolution = 0x0Au;
    *o->batch_size = 0xFFFFu;
    if ((o->h & ZW_F6) != 0u) {
        const uint8_t *bs;
        ZW_RETURN_IF_ERR(zw_r_u8(r, o->resolution));
        ZW_RETURN_IF_ERR(zw_r_take(r, 2u, &bs));
        *o->batch_size = (uint16_t)(bs[0] | (uint16_t)(bs[1] << 8));
    }
    return ZW_OK;
}

zw_result_t zw_dec_init_ack(zw_reader_t *r, zw_init_ack_t *ack) {
    memset(ack, 0, sizeof(*ack));
    init_head_t hd = {0, &ack->version, &ack->whatami, ack->zid, &ack->zid_len, &ack->resolution,
                      &ack->batch_size};
    ZW_RETURN_IF_ERR(dec_init_head(r, true, &hd));
    const uint8_t h = hd.h;
    ZW_RETURN_IF_ERR(zw_r_bytes(r, 0xFFFFu, &ack->cookie, &ack->cookie_len));
    if ((h & ZW_FZ) != 0u) {
        bool more = true;
        while (more) {
            zw_ext_t e;
            ZW_RETURN_IF_ERR(zw_r_ext(r, &e, &more));
            if (e.header == 0x27u) {
                ack->patch = e.value > 255u ? 255u : (uint8_t)e.value;
            } else if (e.header == 0x01u) {
                ack->qos = true;
            } else if (e.header == ZW_EXT_AUTH) {
                ZW_RETURN_IF_ERR(zw_dec_auth_ext(e.body, e.body_len, &ack->has_nonce, &ack->nonce));
            } else if ((e.header & ZW_EXT_M) != 0u) {
                return ZW_ERR_UNSUPPORTED;
            }
        }
    }
    return ZW_OK;
}

zw_result_t zw_enc_open_syn(zw_writer_t *w, uint32_t lease_ms, uint32_t initial_sn,
                            const uint8_t *cookie, size_t cookie_len, const char *user,
                            const char *password, uint64_t nonce) {
    bool secs = lease_ms % 1000u == 0u;
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(ZW_T_OPEN | (secs ? ZW_F6 : 0u) | (user != NULL ? ZW_FZ : 0u))));
    ZW_RETURN_IF_ERR(zw_w_zint(w, secs ? lease_ms / 1000u : lease_ms));
    ZW_RETURN_IF_ERR(zw_w_zint(w, initial_sn));
    ZW_RETURN_IF_ERR(zw_w_bytes(w, cookie, cookie_len));
    if (user == NULL) {
        return ZW_OK;
    }
#if !ZW_WITH_AUTH
    (void)password;
    (void)nonce;
    return ZW_ERR_UNSUPPORTED;
#else
    const size_t ulen = strlen(user);
    const size_t plen = password != NULL ? strlen(password) : 0u;
    if (ulen == 0u || ulen > 128u || plen > 128u) {
        return ZW_ERR_ARG;
    }
    uint8_t key[8];
    for (size_t i = 0; i < sizeof key; i++) {
        key[i] = (uint8_t)(nonce >> (8u * i));
    }
    uint8_t mac[ZW_SHA3_256_LEN];
    zw_hmac_sha3_256(key, sizeof key, password != NULL ? password : "", plen, mac);
    /* usrpwd: ZBuf( zbytes(user), zbytes(hmac) ), inside the Auth ZBuf */
    const size_t inner = zw_zint_len(ulen) + ulen + zw_zint_len(sizeof mac) + sizeof mac;
    const size_t outer = 1u + zw_zint_len(inner) + inner;
    ZW_RETURN_IF_ERR(zw_w_u8(w, ZW_EXT_AUTH));
    ZW_RETURN_IF_ERR(zw_w_zint(w, outer));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(0x40u | ZW_AUTH_USRPWD)));
    ZW_RETURN_IF_ERR(zw_w_zint(w, inner));
    ZW_RETURN_IF_ERR(zw_w_bytes(w, user, ulen));
    const zw_result_t rc = zw_w_bytes(w, mac, sizeof mac);
    memset(mac, 0, sizeof mac);
    return rc;
#endif
}

zw_result_t zw_dec_open_ack(zw_reader_t *r, uint32_t sn_mask, zw_open_ack_t *ack) {
    uint8_t h;
    uint64_t lease;
    ZW_RETURN_IF_ERR(zw_r_u8(r, &h));
    if (ZW_MID(h) != ZW_T_OPEN || (h & ZW_F5) == 0u) {
        return ZW_ERR_PROTOCOL;
    }
    ZW_RETURN_IF_ERR(zw_r_zint(r, UINT32_MAX, &lease));
    if ((h & ZW_F6) != 0u) {
        lease *= 1000u;
    }
    ack->lease_ms = lease > UINT32_MAX ? UINT32_MAX : (uint32_t)lease;
    ZW_RETURN_IF_ERR(zw_r_zint32(r, sn_mask, &ack->initial_sn));
    if ((h & ZW_FZ) != 0u) {
        zw_result_t rc = zw_r_skip_exts(r);
        if (rc < 0) {
            return rc;
        }
    }
    return ZW_OK;
}

zw_result_t zw_dec_init_syn(zw_reader_t *r, zw_init_syn_t *syn) {
    memset(syn, 0, sizeof(*syn));
    init_head_t hd = {0, &syn->version, &syn->whatami, syn->zid, &syn->zid_len, &syn->resolution,
                      &syn->batch_size};
    ZW_RETURN_IF_ERR(dec_init_head(r, false, &hd));
    if ((hd.h & ZW_FZ) != 0u) {
        bool more = true;
        while (more) {
            zw_ext_t e;
            ZW_RETURN_IF_ERR(zw_r_ext(r, &e, &more));
            if (e.header == 0x27u) {
                syn->patch = e.value >= 1u;
            } else if ((e.header & ZW_EXT_M) != 0u) {
                return ZW_ERR_UNSUPPORTED;
            }
        }
    }
    return ZW_OK;
}

zw_result_t zw_enc_init_ack(zw_writer_t *w, const uint8_t *zid, size_t zid_len, uint8_t resolution,
                            uint16_t batch_size, const uint8_t *cookie, size_t cookie_len,
                            bool patch) {
    if (zid_len < 1u || zid_len > 16u) {
        return ZW_ERR_ARG;
    }
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(ZW_T_INIT | ZW_F5 | ZW_F6 | (patch ? ZW_FZ : 0u))));
    ZW_RETURN_IF_ERR(zw_w_u8(w, ZW_PROTO_VERSION));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(((zid_len - 1u) << 4) | ZW_WHATAMI_ROUTER)));
    ZW_RETURN_IF_ERR(zw_w_raw(w, zid, zid_len));
    ZW_RETURN_IF_ERR(zw_w_u8(w, resolution));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(batch_size & 0xFFu)));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(batch_size >> 8)));
    ZW_RETURN_IF_ERR(zw_w_bytes(w, cookie, cookie_len));
    if (patch) {
        ZW_RETURN_IF_ERR(zw_w_u8(w, 0x27u)); /* patch level, z64, last extension */
        ZW_RETURN_IF_ERR(zw_w_zint(w, 1u));
    }
    return ZW_OK;
}

zw_result_t zw_dec_open_syn(zw_reader_t *r, uint32_t sn_mask, zw_open_syn_t *syn) {
    uint8_t h;
    uint64_t lease;
    memset(syn, 0, sizeof(*syn));
    ZW_RETURN_IF_ERR(zw_r_u8(r, &h));
    if (ZW_MID(h) != ZW_T_OPEN || (h & ZW_F5) != 0u) {
        return ZW_ERR_PROTOCOL;
    }
    ZW_RETURN_IF_ERR(zw_r_zint(r, UINT32_MAX, &lease));
    if ((h & ZW_F6) != 0u) {
        lease *= 1000u;
    }
    syn->lease_ms = lease > UINT32_MAX ? UINT32_MAX : (uint32_t)lease;
    ZW_RETURN_IF_ERR(zw_r_zint32(r, sn_mask, &syn->initial_sn));
    ZW_RETURN_IF_ERR(zw_r_bytes(r, 0xFFFFu, &syn->cookie, &syn->cookie_len));
    if ((h & ZW_FZ) != 0u) {
        zw_result_t rc = zw_r_skip_exts(r);
        if (rc < 0) {
            return rc;
        }
    }
    return ZW_OK;
}

zw_result_t zw_enc_open_ack(zw_writer_t *w, uint32_t lease_ms, uint32_t initial_sn) {
    const bool secs = lease_ms % 1000u == 0u;
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(ZW_T_OPEN | ZW_F5 | (secs ? ZW_F6 : 0u))));
    ZW_RETURN_IF_ERR(zw_w_zint(w, secs ? lease_ms / 1000u : lease_ms));
    return zw_w_zint(w, initial_sn);
}

uint32_t zw_sn_mask_for(uint8_t resolution) {
    switch (resolution & 0x03u) {
    case 0u:
        return 0x7Fu;
    case 1u:
        return 0x3FFFu;
    default: /* 32 bit; 64-bit is never negotiated because we propose 32 */
        return 0x0FFFFFFFu;
    }
}

/* ---------------------------------------------------------------- bodies */

static zw_result_t dec_timestamp(zw_reader_t *r, uint64_t *t) {
    const uint8_t *id;
    size_t n;
    ZW_RETURN_IF_ERR(zw_r_zint(r, UINT64_MAX, t));
    ZW_RETURN_IF_ERR(zw_r_bytes(r, 16u, &id, &n));
    return n == 0u ? ZW_ERR_MALFORMED : ZW_OK;
}

static zw_result_t dec_encoding(zw_reader_t *r, zw_sample_t *smp) {
    uint64_t v;
    ZW_RETURN_IF_ERR(zw_r_zint(r, 0x1FFFFu, &v));
    smp->encoding_id = (uint16_t)(v >> 1);
    if ((v & 1u) != 0u) {
        ZW_RETURN_IF_ERR(zw_r_bytes(r, 255u, &smp->schema, &smp->schema_len));
    }
    return ZW_OK;
}

/* PUT or DEL body (zenoh-wire.md §8.2, §8.3), header byte included. */
static zw_result_t dec_put_del(zw_reader_t *r, zw_sample_t *smp) {
    uint8_t h;
    bool unsupported = false;
    ZW_RETURN_IF_ERR(zw_r_u8(r, &h));
    uint8_t mid = ZW_MID(h);
    if (mid != ZW_B_PUT && mid != ZW_B_DEL) {
        return ZW_ERR_MALFORMED;
    }
    smp->kind = mid == ZW_B_PUT ? ZW_SAMPLE_PUT : ZW_SAMPLE_DELETE;
    if ((h & ZW_F5) != 0u) {
        ZW_RETURN_IF_ERR(dec_timestamp(r, &smp->timestamp_ntp64));
        smp->has_timestamp = true;
    }
    if (mid == ZW_B_PUT && (h & ZW_F6) != 0u) {
        ZW_RETURN_IF_ERR(dec_encoding(r, smp));
    }
    if ((h & ZW_FZ) != 0u) {
        const uint8_t att_id = mid == ZW_B_PUT ? 0x43u : 0x42u;
        bool more = true;
        while (more) {
            zw_ext_t e;
            ZW_RETURN_IF_ERR(zw_r_ext(r, &e, &more));
            if (e.header == att_id) {
                smp->attachment = e.body;
                smp->attachment_len = e.body_len;
            } else if ((e.header & ZW_EXT_M) != 0u) {
                unsupported = true; /* e.g. a shared-memory payload */
            }
        }
    }
    if (mid == ZW_B_PUT) {
        ZW_RETURN_IF_ERR(zw_r_bytes(r, UINT32_MAX, &smp->payload, &smp->payload_len));
    }
    return unsupported ? ZW_ERR_UNSUPPORTED : ZW_OK;
}

static zw_result_t dec_wire_expr(zw_reader_t *r, bool named, uint16_t *scope,
                                 const uint8_t **suffix, size_t *suffix_len) {
    uint32_t sc;
    ZW_RETURN_IF_ERR(zw_r_zint32(r, 0xFFFFu, &sc));
    *scope = (uint16_t)sc;
    *suffix = NULL;
    *suffix_len = 0;
    if (named) {
        ZW_RETURN_IF_ERR(zw_r_bytes(r, 0xFFFFu, suffix, suffix_len));
    }
    return ZW_OK;
}

zw_result_t zw_dec_push(zw_reader_t *r, uint8_t h, zw_push_t *push) {
    bool unsupported = false;
    memset(push, 0, sizeof(*push));
    push->mapping_sender = (h & ZW_F6) != 0u;
    ZW_RETURN_IF_ERR(
        dec_wire_expr(r, (h & ZW_F5) != 0u, &push->scope, &push->suffix, &push->suffix_len));
    if ((h & ZW_FZ) != 0u) {
        ZW_SOFT(zw_r_skip_exts(r), unsupported);
    }
    ZW_SOFT(dec_put_del(r, &push->sample), unsupported);
    return unsupported ? ZW_ERR_UNSUPPORTED : ZW_OK;
}

zw_result_t zw_enc_push_head(zw_writer_t *w, uint16_t scope, const char *suffix,
                             size_t suffix_len) {
    uint8_t h = ZW_N_PUSH;
    if (suffix != NULL && suffix_len > 0u) {
        h = (uint8_t)(h | ZW_F5);
    }
    if (scope != 0u) {
        h = (uint8_t)(h | ZW_F6); /* the id is ours: sender's mapping */
    }
    ZW_RETURN_IF_ERR(zw_w_u8(w, h));
    ZW_RETURN_IF_ERR(zw_w_zint(w, scope));
    if ((h & ZW_F5) != 0u) {
        ZW_RETURN_IF_ERR(zw_w_bytes(w, suffix, suffix_len));
    }
    return ZW_OK;
}

zw_result_t zw_enc_put_head(zw_writer_t *w, const zw_put_options_t *po, size_t payload_len) {
    bool enc = po != NULL && (po->has_encoding || po->schema_len > 0u);
    bool att = po != NULL && po->attachment != NULL;
    uint8_t h = ZW_B_PUT;
    if (enc) {
        h = (uint8_t)(h | ZW_F6);
    }
    if (att) {
        h = (uint8_t)(h | ZW_FZ);
    }
    ZW_RETURN_IF_ERR(zw_w_u8(w, h));
    if (enc) {
        bool has_schema = po->schema != NULL && po->schema_len > 0u;
        if (po->schema_len > 255u) {
            return ZW_ERR_ARG;
        }
        ZW_RETURN_IF_ERR(zw_w_zint(w, ((uint64_t)po->encoding_id << 1) | (has_schema ? 1u : 0u)));
        if (has_schema) {
            ZW_RETURN_IF_ERR(zw_w_bytes(w, po->schema, po->schema_len));
        }
    }
    if (att) {
        ZW_RETURN_IF_ERR(zw_w_u8(w, 0x43u)); /* attachment, zbuf, last */
        ZW_RETURN_IF_ERR(zw_w_bytes(w, po->attachment, po->attachment_len));
    }
    return zw_w_zint(w, payload_len);
}

zw_result_t zw_enc_del(zw_writer_t *w, const uint8_t *att, size_t att_len) {
    if (att == NULL) {
        return zw_w_u8(w, ZW_B_DEL);
    }
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(ZW_B_DEL | ZW_FZ)));
    ZW_RETURN_IF_ERR(zw_w_u8(w, 0x42u)); /* DEL attachment id differs from PUT's */
    return zw_w_bytes(w, att, att_len);
}

/* ---------------------------------------------------------- declarations */

zw_result_t zw_enc_declare(zw_writer_t *w, uint8_t decl_id, uint32_t id, const char *key,
                           size_t key_len) {
    ZW_RETURN_IF_ERR(zw_w_u8(w, ZW_N_DECLARE));
    ZW_RETURN_IF_ERR(zw_w_u8(w, (uint8_t)(decl_id | ZW_F5))); /* N: suffix follows */
    ZW_RETURN_IF_ERR(zw_w_zint(w, id));
    ZW_RETURN_IF_ERR(zw_w_zint(w, 0u)); /* scope 0: full key */
    return zw_w_bytes(w, key, key_len);
}

zw_result_t zw_enc_undeclare(zw_writer_t *w, uint8_t decl_id, uint32_t id) {
    ZW_RETURN_IF_ERR(zw_w_u8(w, ZW_N_DECLARE));
    ZW_RETURN_IF_ERR(zw_w_u8(w, decl_id));
    return zw_w_zint(w, id);
}

zw_result_t zw_dec_declare(zw_reader_t *r, uint8_t h, zw_declare_t *d) {
    uint8_t dh;
    bool unsupported = false;
    memset(d, 0, sizeof(*d));
    if ((h & ZW_F5) != 0u) {
        d->has_interest = true;
        ZW_RETURN_IF_ERR(zw_r_zint32(r, UINT32_MAX, &d->interest_id));
    }
    if ((h & ZW_FZ) != 0u) {
        ZW_SOFT(zw_r_skip_exts(r), unsupported);
    }
    ZW_RETURN_IF_ERR(zw_r_u8(r, &dh));
    d->decl_id = ZW_MID(dh);
    switch (d->decl_id) {
    case ZW_D_KEYEXPR:
        ZW_RETURN_IF_ERR(zw_r_zint32(r, 0xFFFFu, &d->id));
        if (d->id == 0u) {
            return ZW_ERR_MALFORMED;
        }
        ZW_RETURN_IF_ERR(dec_wire_expr(r, (dh & ZW_F5) != 0u, &d->scope, &d->suffix, &d->suffix_len));
        break;
    case ZW_U_KEYEXPR:
        ZW_RETURN_IF_ERR(zw_r_zint32(r, 0xFFFFu, &d->id));
        break;
    case ZW_D_SUBSCRIBER:
    case ZW_D_QUERYABLE:
    case ZW_D_TOKEN:
        ZW_RETURN_IF_ERR(zw_r_zint32(r, UINT32_MAX, &d->id));
        ZW_RETURN_IF_ERR(dec_wire_expr(r, (dh & ZW_F5) != 0u, &d->scope, &d->suffix, &d->suffix_len));
        break;
    case ZW_U_SUBSCRIBER:
    case ZW_U_QUERYABLE:
    case ZW_U_TOKEN:
        ZW_RETURN_IF_ERR(zw_r_zint32(r, UINT32_MAX, &d->id));
        break;
    case ZW_D_FINAL:
        break;
    default:
        return ZW_ERR_MALFORMED;
    }
    if ((dh & ZW_FZ) != 0u) {
        ZW_SOFT(zw_r_skip_exts(r), unsupported);
    }
    return unsupported ? ZW_ERR_UNSUPPORTED : ZW_OK;
}

zw_result_t zw_dec_interest(zw_reader_t *r, uint8_t h, uint32_t *id, uint8_t *mode) {
    bool unsupported = false;
    *mode = (uint8_t)((h >> 5) & 0x03u);
    ZW_RETURN_IF_ERR(zw_r_zint32(r, UINT32_MAX, id));
    if (*mode != 0u) {
        uint8_t opt;
        ZW_RETURN_IF_ERR(zw_r_u8(r, &opt));
        if ((opt & 0x10u) != 0u) { /* restricted to one key expression */
            uint16_t scope;
            const uint8_t *sfx;
            size_t n;
            ZW_RETURN_IF_ERR(dec_wire_expr(r, (opt & 0x20u) != 0u, &scope, &sfx, &n));
        }
    }
    if ((h & ZW_FZ) != 0u) {
        ZW_SOFT(zw_r_skip_exts(r), unsupported);
    }
    return unsupported ? ZW_ERR_UNSUPPORTED : ZW_OK;
}

/* request id, wire expression and extensions of REQUEST/RESPONSE. */
static zw_result_t skip_req_head(zw_reader_t *r, uint8_t h, bool *unsupported) {
    uint64_t rid;
    uint16_t scope;
    const uint8_t *sfx;
    size_t n;
    ZW_RETURN_IF_ERR(zw_r_zint(r, UINT64_MAX, &rid));
    ZW_RETURN_IF_ERR(dec_wire_expr(r, (h & ZW_F5) != 0u, &scope, &sfx, &n));
    if ((h & ZW_FZ) != 0u) {
        ZW_SOFT(zw_r_skip_exts(r), *unsupported);
    }
    return ZW_OK;
}

zw_result_t zw_skip_network(zw_reader_t *r, uint8_t h) {
    bool unsupported = false;
    uint64_t v;
    const uint8_t *p;
    size_t n;
    uint8_t bh;
    switch (ZW_MID(h)) {
    case ZW_N_REQUEST:
        ZW_RETURN_IF_ERR(skip_req_head(r, h, &unsupported));
        ZW_RETURN_IF_ERR(zw_r_u8(r, &bh));
        if (ZW_MID(bh) != ZW_B_QUERY) {
            return ZW_ERR_MALFORMED;
        }
        if ((bh & ZW_F5) != 0u) {
            ZW_RETURN_IF_ERR(zw_r_zint(r, UINT64_MAX, &v));
        }
        if ((bh & ZW_F6) != 0u) {
            ZW_RETURN_IF_ERR(zw_r_bytes(r, UINT32_MAX, &p, &n));
        }
        if ((bh & ZW_FZ) != 0u) {
            ZW_SOFT(zw_r_skip_exts(r), unsupported);
        }
        break;
    case ZW_N_RESPONSE:
        ZW_RETURN_IF_ERR(skip_req_head(r, h, &unsupported));
        ZW_RETURN_IF_ERR(zw_r_u8(r, &bh));
        if (ZW_MID(bh) == ZW_B_REPLY) {
            zw_sample_t smp;
            if ((bh & ZW_F5) != 0u) {
                ZW_RETURN_IF_ERR(zw_r_zint(r, UINT64_MAX, &v));
            }
            if ((bh & ZW_FZ) != 0u) {
                ZW_SOFT(zw_r_skip_exts(r), unsupported);
            }
            memset(&smp, 0, sizeof(smp));
            ZW_SOFT(dec_put_del(r, &smp), unsupported);
        } else if (ZW_MID(bh) == ZW_B_ERR) {
            zw_sample_t smp;
            memset(&smp, 0, sizeof(smp));
            if ((bh & ZW_F6) != 0u) {
                ZW_RETURN_IF_ERR(dec_encoding(r, &smp));
            }
            if ((bh & ZW_FZ) != 0u) {
                ZW_SOFT(zw_r_skip_exts(r), unsupported);
            }
            ZW_RETURN_IF_ERR(zw_r_bytes(r, UINT32_MAX, &p, &n));
        } else {
            return ZW_ERR_MALFORMED;
        }
        break;
    case ZW_N_RESPONSE_FINAL:
        ZW_RETURN_IF_ERR(zw_r_zint(r, UINT64_MAX, &v));
        if ((h & ZW_FZ) != 0u) {
            ZW_SOFT(zw_r_skip_exts(r), unsupported);
        }
        break;
    case ZW_N_OAM:
        ZW_RETURN_IF_ERR(zw_r_zint(r, 0xFFFFu, &v));
        if ((h & ZW_FZ) != 0u) {
            ZW_SOFT(zw_r_skip_exts(r), unsupported);
        }
        switch ((h >> 5) & 0x03u) {
        case 0u:
            break;
        case 1u:
            ZW_RETURN_IF_ERR(zw_r_zint(r, UINT64_MAX, &v));
            break;
        case 2u:
            ZW_RETURN_IF_ERR(zw_r_bytes(r, UINT32_MAX, &p, &n));
            break;
        default:
            return ZW_ERR_MALFORMED;
        }
        break;
    default:
        return ZW_ERR_MALFORMED;
    }
    return unsupported ? ZW_ERR_UNSUPPORTED : ZW_OK;
}
