/* om_cfgfile.c - start-up configuration from a robot TOML or a flat key = value file. */
#define _POSIX_C_SOURCE 200809L
#include "om_cfgfile.h"

#include <ctype.h>
#include <errno.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef enum { K_F32, K_U16, K_U8, K_FLAG, K_PIDHZ } om_kind_t;

typedef struct {
    const char *table; /* the robot file's table: pid, wheels ([[wheels]] or [wheel_defaults]), timeouts, rates */
    const char *key;   /* its key there */
    const char *field; /* the WheelConfig field: the flat form's spelling (the key works too) */
    om_kind_t kind;
    size_t offset;
    uint8_t flag;
} om_key_t;

/* The robot file's spelling of every WheelConfig field and flag bit: generated from
 * schemas/messages.toml, the one the master builds its WheelConfig from. */
static const om_key_t om_keys[] = {
#include "om_cfgfile_keys.inc"
};
_Static_assert(sizeof om_keys / sizeof om_keys[0] <= 32, "om_cfgfile_load keeps one bit per key");

/* A key of the flat form (key = value, no table, or [slave]): a field name or a file key. */
static const om_key_t *om_find(const char *name) {
    for (size_t i = 0; i < sizeof om_keys / sizeof om_keys[0]; i++) {
        if (strcmp(om_keys[i].field, name) == 0 || strcmp(om_keys[i].key, name) == 0) {
            return &om_keys[i];
        }
    }
    return NULL;
}

/* The key ``key`` of robot-file table ``table``, or NULL when the slave does not take it. */
static const om_key_t *om_find_in(const char *table, const char *key) {
    const char *t = strcmp(table, "wheel_defaults") == 0 ? "wheels" : table;
    for (size_t i = 0; i < sizeof om_keys / sizeof om_keys[0]; i++) {
        if (strcmp(om_keys[i].table, t) == 0 && strcmp(om_keys[i].key, key) == 0) {
            return &om_keys[i];
        }
    }
    return NULL;
}

static char *om_trim(char *s) {
    while (isspace((unsigned char)*s)) {
        s++;
    }
    char *e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1])) {
        *--e = '\0';
    }
    return s;
}

static int om_set(const om_key_t *k, const char *val, om_wheel_config_t *cfg, uint32_t *pid_hz) {
    char *end = NULL;
    if (k->kind == K_FLAG) {
        if (strcmp(val, "true") == 0) {
            cfg->flags = (uint8_t)(cfg->flags | k->flag);
        } else if (strcmp(val, "false") == 0) {
            cfg->flags = (uint8_t)(cfg->flags & (uint8_t)~k->flag);
        } else {
            return -1;
        }
        return 0;
    }
    errno = 0;
    if (k->kind == K_F32) {
        const float v = strtof(val, &end);
        if (end == val || *end != '\0' || errno != 0) {
            return -1;
        }
        memcpy((char *)cfg + k->offset, &v, sizeof v);
        return 0;
    }
    const long v = strtol(val, &end, 10);
    if (end == val || *end != '\0' || errno != 0 || v < 0) {
        return -1;
    }
    if (k->kind == K_U16 && v <= 65535) {
        const uint16_t u = (uint16_t)v;
        memcpy((char *)cfg + k->offset, &u, sizeof u);
    } else if (k->kind == K_U8 && v <= 255) {
        const uint8_t u = (uint8_t)v;
        memcpy((char *)cfg + k->offset, &u, sizeof u);
    } else if (k->kind == K_PIDHZ && v >= 1 && v <= 65535) {
        *pid_hz = (uint32_t)v;
        cfg->pid_hz = (uint16_t)v; /* checked with the rest (om_cfg_check) */
    } else {
        return -1;
    }
    return 0;
}

int om_cfgfile_load(const char *path, uint8_t wheel, om_wheel_config_t *cfg, uint32_t *pid_hz,
                    char *err, size_t err_cap) {
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        (void)snprintf(err, err_cap, "%s: cannot be read: %s", path, strerror(errno));
        return -1;
    }
    char line[512];
    char table[64] = "";
    unsigned wheels_seen = 0;
    uint32_t own = 0; /* bit i: om_keys[i] set by this wheel's [[wheels]] entry */
    unsigned lineno = 0;
    int depth = 0; /* open '[' of a multi-line array value being skipped */
    int rc = 0;
    while (rc == 0 && fgets(line, sizeof line, f) != NULL) {
        lineno++;
        char *hash = strchr(line, '#'); /* no '#' inside the strings we read */
        if (hash != NULL) {
            *hash = '\0';
        }
        char *s = om_trim(line);
        if (depth > 0) {
            for (const char *c = s; *c; c++) {
                depth += (*c == '[') - (*c == ']');
            }
            continue;
        }
        if (*s == '\0') {
            continue;
        }
        if (s[0] == '[') {
            const bool array = s[1] == '[';
            char *name = s + (array ? 2 : 1);
            char *close = strchr(name, ']');
            if (close == NULL) {
                (void)snprintf(err, err_cap, "%s:%u: bad table header", path, lineno);
                rc = -1;
                break;
            }
            *close = '\0';
            name = om_trim(name);
            (void)snprintf(table, sizeof table, "%s", name);
            if (array && strcmp(table, "wheels") == 0) {
                wheels_seen++;
            }
            continue;
        }
        char *eq = strchr(s, '=');
        if (eq == NULL) {
            (void)snprintf(err, err_cap, "%s:%u: expected key = value", path, lineno);
            rc = -1;
            break;
        }
        *eq = '\0';
        char *key = om_trim(s);
        char *val = om_trim(eq + 1);
        if (val[0] == '[') {
            for (const char *c = val; *c; c++) {
                depth += (*c == '[') - (*c == ']');
            }
            continue; /* arrays are never ours */
        }
        const bool flat = table[0] == '\0' || strcmp(table, "slave") == 0;
        const om_key_t *k = flat ? om_find(key) : om_find_in(table, key);
        if (flat) {
            if (k == NULL) {
                if (val[0] == '"') {
                    continue; /* robot file top level: name, prefix */
                }
                (void)snprintf(err, err_cap, "%s:%u: unknown key %s", path, lineno, key);
                rc = -1;
                break;
            }
        } else if (k == NULL || (strcmp(table, "wheels") == 0 && wheels_seen != wheel)) {
            continue; /* not the slave's (the master's, the simulator's), or another wheel's */
        } else {
            /* The wheel's own [[wheels]] entry wins over [wheel_defaults], wherever each is. */
            const uint32_t bit = 1u << (uint32_t)(k - om_keys);
            if (strcmp(table, "wheels") == 0) {
                own |= bit;
            } else if (strcmp(table, "wheel_defaults") == 0 && (own & bit) != 0u) {
                continue;
            }
        }
        if (om_set(k, val, cfg, pid_hz) != 0) {
            (void)snprintf(err, err_cap, "%s:%u: %s: bad value %s", path, lineno, key, val);
            rc = -1;
        }
    }
    (void)fclose(f);
    if (rc == 0 && wheels_seen > 0u && wheel > wheels_seen) {
        /* a robot file: the wheel must be one of its [[wheels]], or we would run on defaults */
        (void)snprintf(err, err_cap, "%s: wheel %u is not in the robot file (%u [[wheels]])", path,
                       (unsigned)wheel, wheels_seen);
        rc = -1;
    }
    return rc;
}

int om_cfgfile_robot_name(const char *path, char *name, size_t cap, char *err, size_t err_cap) {
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        (void)snprintf(err, err_cap, "%s: cannot be read: %s", path, strerror(errno));
        return -1;
    }
    char line[256];
    int rc = -1;
    while (fgets(line, (int)sizeof line, f) != NULL) {
        char *t = om_trim(line);
        if (t[0] == '[') {
            break; /* the name is a top-level key */
        }
        if (strncmp(t, "name", 4u) != 0) {
            continue;
        }
        char *eq = om_trim(t + 4);
        if (eq[0] != '=') {
            continue;
        }
        char *v = om_trim(eq + 1);
        char *hash = strchr(v, '#');
        if (hash != NULL) {
            *hash = '\0';
            v = om_trim(v);
        }
        const size_t n = strlen(v);
        if (n >= 2u && v[0] == '"' && v[n - 1u] == '"' && n - 2u < cap && n > 2u) {
            memcpy(name, v + 1, n - 2u);
            name[n - 2u] = '\0';
            rc = 0;
        }
        break;
    }
    (void)fclose(f);
    if (rc != 0) {
        (void)snprintf(err, err_cap, "%s: no robot name (name = \"...\" before the first [table])", path);
    }
    return rc;
}
