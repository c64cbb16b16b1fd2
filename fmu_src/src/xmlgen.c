/* Build-time tool: writes modelDescription.xml (FMI 2.0 or 3.0) and buildDescription.xml for
 * one model from its variable table (config.h), so the XML and the binary cannot disagree, and
 * derives the instantiation token from that table.
 *
 *   xmlgen fmi2  OUT.xml SOURCE.c...   FMI 2.0 model description (sources listed as SourceFiles)
 *   xmlgen fmi3  OUT.xml               FMI 3.0 model description
 *   xmlgen build OUT.xml SOURCE.c...   FMI 3.0 buildDescription.xml
 *   xmlgen token OUT.h                 fmu_token.h: INSTANTIATION_TOKEN for the binary
 *   xmlgen interface OUT.txt           the text the token hashes (see interface_text)
 *
 * The token is a UUID (version 8) made of the first 16 bytes of SHA-256 over interface_text: the
 * model identifier, the enumeration items and, per variable, value reference, name, type,
 * causality, variability and the start, min, max and unit written to the XML. Any change of the
 * interface gives a new token; the same table always gives the same one.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h" /* built with DOBCBF_XMLGEN: without fmu_token.h, which this tool writes */

#define ROW(id, name, type, caus, var, start, min, max, unit, desc) \
    {name, type, caus, var, start, min, max, unit, desc},
static const VarInfo vars[NUMBER_OF_VARIABLES] = {MODEL_VARIABLES(ROW)};
#undef ROW

/* Units used by the models and their SI base-unit exponents. */
typedef struct {
    const char *name;
    int kg, m, s, rad;
} UnitInfo;

static const UnitInfo units[] = {
    {"m", 0, 1, 0, 0},        {"m2", 0, 2, 0, 0},     {"m/s", 0, 1, -1, 0},
    {"m/s2", 0, 1, -2, 0},    {"m2/s", 0, 2, -1, 0},  {"m2/s2", 0, 2, -2, 0},
    {"rad", 0, 0, 0, 1},      {"rad/s", 0, 0, -1, 1}, {"rad/s2", 0, 0, -2, 1},
    {"s", 0, 0, 1, 0},        {"1/s", 0, 0, -1, 0},   {"1/s2", 0, 0, -2, 0},
    {"N", 1, 1, -2, 0},       {"kg", 1, 0, 0, 0},     {"kg.m2", 1, 2, 0, 0},
};
#define NUNITS ((int)(sizeof(units) / sizeof(units[0])))

static void xml_text(FILE *f, const char *s) {
    for (; *s; s++) {
        switch (*s) {
        case '&':
            fputs("&amp;", f);
            break;
        case '<':
            fputs("&lt;", f);
            break;
        case '>':
            fputs("&gt;", f);
            break;
        case '"':
            fputs("&quot;", f);
            break;
        default:
            fputc(*s, f);
        }
    }
}

/* Shortest decimal text that reads back as the same double. */
static void format_number(char *buf, size_t size, double v) {
    int prec;
    for (prec = 1; prec <= 17; prec++) {
        snprintf(buf, size, "%.*g", prec, v);
        if (strtod(buf, NULL) == v) {
            break;
        }
    }
}

static void number(FILE *f, double v) {
    char buf[40];
    format_number(buf, sizeof(buf), v);
    fputs(buf, f);
}

static const char *causality_name(VarCausality c) {
    switch (c) {
    case C_INDEPENDENT:
        return "independent";
    case C_PARAMETER:
        return "parameter";
    case C_INPUT:
        return "input";
    default:
        return "output";
    }
}

static const char *variability_name(VarVariability v) {
    switch (v) {
    case V_CONSTANT:
        return "constant";
    case V_FIXED:
        return "fixed";
    case V_TUNABLE:
        return "tunable";
    case V_DISCRETE:
        return "discrete";
    default:
        return "continuous";
    }
}

static int unit_known(const char *u) {
    int i;
    for (i = 0; i < NUNITS; i++) {
        if (strcmp(units[i].name, u) == 0) {
            return 1;
        }
    }
    return 0;
}

static int check_table(void) {
    int i;
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        if (vars[i].unit[0] != '\0' && !unit_known(vars[i].unit)) {
            fprintf(stderr, "xmlgen: variable %s has unknown unit '%s'\n", vars[i].name,
                    vars[i].unit);
            return 0;
        }
        if (vars[i].causality != C_INDEPENDENT && vars[i].causality != C_OUTPUT &&
            (vars[i].start < vars[i].min || vars[i].start > vars[i].max)) {
            fprintf(stderr, "xmlgen: start of %s outside [min, max]\n", vars[i].name);
            return 0;
        }
    }
    if (vars[0].causality != C_INDEPENDENT) {
        fprintf(stderr, "xmlgen: value reference 0 must be the independent variable time\n");
        return 0;
    }
    return 1;
}

static void unit_definitions(FILE *f) {
    int i, j, used;
    fputs("  <UnitDefinitions>\n", f);
    for (i = 0; i < NUNITS; i++) {
        used = 0;
        for (j = 0; j < NUMBER_OF_VARIABLES; j++) {
            if (strcmp(vars[j].unit, units[i].name) == 0) {
                used = 1;
            }
        }
        if (!used) {
            continue;
        }
        fprintf(f, "    <Unit name=\"%s\">\n      <BaseUnit", units[i].name);
        if (units[i].kg) {
            fprintf(f, " kg=\"%d\"", units[i].kg);
        }
        if (units[i].m) {
            fprintf(f, " m=\"%d\"", units[i].m);
        }
        if (units[i].s) {
            fprintf(f, " s=\"%d\"", units[i].s);
        }
        if (units[i].rad) {
            fprintf(f, " rad=\"%d\"", units[i].rad);
        }
        fputs("/>\n    </Unit>\n", f);
    }
    fputs("  </UnitDefinitions>\n", f);
}

static void log_categories(FILE *f) {
    int k;
    fputs("  <LogCategories>\n", f);
    for (k = 0; k < NUMBER_OF_LOG_CATEGORIES; k++) {
        static const char *const names[] = DOBCBF_LOG_CATEGORY_NAMES;
        static const char *const descriptions[] = DOBCBF_LOG_CATEGORY_DESCRIPTIONS;
        fprintf(f, "    <Category name=\"%s\" description=\"%s\"/>\n", names[k], descriptions[k]);
    }
    fputs("  </LogCategories>\n", f);
}

static void instantiation_token(char out[40]);

static void header(FILE *f, int fmi3) {
    char token[40];
    instantiation_token(token);
    fputs("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription\n", f);
    fprintf(f, "  fmiVersion=\"%s\"\n  modelName=\"%s\"\n", fmi3 ? "3.0" : "2.0", MODEL_IDENTIFIER);
    fprintf(f, "  %s=\"%s\"\n", fmi3 ? "instantiationToken" : "guid", token);
    fputs("  description=\"", f);
    xml_text(f, MODEL_DESCRIPTION);
    fputs("\"\n  generationTool=\"dobcbf fmu_src\"\n", f);
    fputs("  variableNamingConvention=\"structured\"", f);
    if (!fmi3) {
        fputs("\n  numberOfEventIndicators=\"0\"", f);
    }
    fputs(">\n\n", f);
}

static void default_experiment(FILE *f) {
    fputs("  <DefaultExperiment startTime=\"0\" stopTime=\"", f);
    number(f, DEFAULT_STOP_TIME);
    fputs("\" stepSize=\"", f);
    number(f, DEFAULT_STEP_SIZE);
    fputs("\"/>\n", f);
}

/* A value of the variable's type: integers (Integer, Int32, Enumeration) without exponent. */
static void format_typed(char *buf, size_t size, const VarInfo *v, double value) {
    if (v->type == T_REAL) {
        format_number(buf, size, value);
    } else {
        snprintf(buf, size, "%ld", (long)value);
    }
}

static void typed_number(FILE *f, const VarInfo *v, double value) {
    char buf[40];
    format_typed(buf, sizeof(buf), v, value);
    fputs(buf, f);
}

static int has_start(const VarInfo *v) {
    return v->causality == C_PARAMETER || v->causality == C_INPUT;
}

/* The start attribute's text (Booleans as true/false). */
static void format_start(char *buf, size_t size, const VarInfo *v) {
    if (v->type == T_BOOLEAN) {
        snprintf(buf, size, "%s", v->start != 0.0 ? "true" : "false");
    } else {
        format_typed(buf, size, v, v->start);
    }
}

/* ---- the instantiation token ---- */

/* SHA-256 (FIPS 180-4), enough for hashing the short interface text. */
typedef struct {
    unsigned long h[8]; /* 32-bit words in unsigned long: C99 guarantees at least 32 bits */
    unsigned char block[64];
    size_t used;
    unsigned long long length;
} Sha256;

#define ROTR(x, n) ((((x) >> (n)) | ((x) << (32 - (n)))) & 0xffffffffUL)

static void sha256_compress(Sha256 *c) {
    static const unsigned long k[64] = {
        0x428a2f98UL, 0x71374491UL, 0xb5c0fbcfUL, 0xe9b5dba5UL, 0x3956c25bUL, 0x59f111f1UL,
        0x923f82a4UL, 0xab1c5ed5UL, 0xd807aa98UL, 0x12835b01UL, 0x243185beUL, 0x550c7dc3UL,
        0x72be5d74UL, 0x80deb1feUL, 0x9bdc06a7UL, 0xc19bf174UL, 0xe49b69c1UL, 0xefbe4786UL,
        0x0fc19dc6UL, 0x240ca1ccUL, 0x2de92c6fUL, 0x4a7484aaUL, 0x5cb0a9dcUL, 0x76f988daUL,
        0x983e5152UL, 0xa831c66dUL, 0xb00327c8UL, 0xbf597fc7UL, 0xc6e00bf3UL, 0xd5a79147UL,
        0x06ca6351UL, 0x14292967UL, 0x27b70a85UL, 0x2e1b2138UL, 0x4d2c6dfcUL, 0x53380d13UL,
        0x650a7354UL, 0x766a0abbUL, 0x81c2c92eUL, 0x92722c85UL, 0xa2bfe8a1UL, 0xa81a664bUL,
        0xc24b8b70UL, 0xc76c51a3UL, 0xd192e819UL, 0xd6990624UL, 0xf40e3585UL, 0x106aa070UL,
        0x19a4c116UL, 0x1e376c08UL, 0x2748774cUL, 0x34b0bcb5UL, 0x391c0cb3UL, 0x4ed8aa4aUL,
        0x5b9cca4fUL, 0x682e6ff3UL, 0x748f82eeUL, 0x78a5636fUL, 0x84c87814UL, 0x8cc70208UL,
        0x90befffaUL, 0xa4506cebUL, 0xbef9a3f7UL, 0xc67178f2UL};
    unsigned long w[64], a, b, cc, d, e, f, g, h, t1, t2;
    int i;
    for (i = 0; i < 16; i++) {
        w[i] = ((unsigned long)c->block[4 * i] << 24) | ((unsigned long)c->block[4 * i + 1] << 16) |
               ((unsigned long)c->block[4 * i + 2] << 8) | (unsigned long)c->block[4 * i + 3];
    }
    for (i = 16; i < 64; i++) {
        unsigned long s0 = ROTR(w[i - 15], 7) ^ ROTR(w[i - 15], 18) ^ (w[i - 15] >> 3);
        unsigned long s1 = ROTR(w[i - 2], 17) ^ ROTR(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = (w[i - 16] + s0 + w[i - 7] + s1) & 0xffffffffUL;
    }
    a = c->h[0];
    b = c->h[1];
    cc = c->h[2];
    d = c->h[3];
    e = c->h[4];
    f = c->h[5];
    g = c->h[6];
    h = c->h[7];
    for (i = 0; i < 64; i++) {
        t1 = (h + (ROTR(e, 6) ^ ROTR(e, 11) ^ ROTR(e, 25)) + ((e & f) ^ (~e & g)) + k[i] + w[i]) &
             0xffffffffUL;
        t2 = ((ROTR(a, 2) ^ ROTR(a, 13) ^ ROTR(a, 22)) + ((a & b) ^ (a & cc) ^ (b & cc))) &
             0xffffffffUL;
        h = g;
        g = f;
        f = e;
        e = (d + t1) & 0xffffffffUL;
        d = cc;
        cc = b;
        b = a;
        a = (t1 + t2) & 0xffffffffUL;
    }
    c->h[0] = (c->h[0] + a) & 0xffffffffUL;
    c->h[1] = (c->h[1] + b) & 0xffffffffUL;
    c->h[2] = (c->h[2] + cc) & 0xffffffffUL;
    c->h[3] = (c->h[3] + d) & 0xffffffffUL;
    c->h[4] = (c->h[4] + e) & 0xffffffffUL;
    c->h[5] = (c->h[5] + f) & 0xffffffffUL;
    c->h[6] = (c->h[6] + g) & 0xffffffffUL;
    c->h[7] = (c->h[7] + h) & 0xffffffffUL;
}

static void sha256_init(Sha256 *c) {
    static const unsigned long h0[8] = {0x6a09e667UL, 0xbb67ae85UL, 0x3c6ef372UL, 0xa54ff53aUL,
                                        0x510e527fUL, 0x9b05688cUL, 0x1f83d9abUL, 0x5be0cd19UL};
    memcpy(c->h, h0, sizeof(h0));
    c->used = 0;
    c->length = 0;
}

static void sha256_update(Sha256 *c, const char *data, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) {
        c->block[c->used++] = (unsigned char)data[i];
        if (c->used == 64) {
            sha256_compress(c);
            c->used = 0;
        }
    }
    c->length += n;
}

static void sha256_final(Sha256 *c, unsigned char digest[32]) {
    unsigned long long bits = c->length * 8u;
    int i;
    c->block[c->used++] = 0x80;
    if (c->used > 56) {
        while (c->used < 64) {
            c->block[c->used++] = 0;
        }
        sha256_compress(c);
        c->used = 0;
    }
    while (c->used < 56) {
        c->block[c->used++] = 0;
    }
    for (i = 7; i >= 0; i--) {
        c->block[c->used++] = (unsigned char)(bits >> (8 * i));
    }
    sha256_compress(c);
    for (i = 0; i < 32; i++) {
        digest[i] = (unsigned char)(c->h[i / 4] >> (24 - 8 * (i % 4)));
    }
}

/* The interface text goes to a hash and, for `xmlgen interface`, to a file. */
typedef struct {
    Sha256 *hash;
    FILE *file;
} Sink;

static void emit(Sink *s, const char *text) {
    if (s->hash != NULL) {
        sha256_update(s->hash, text, strlen(text));
    }
    if (s->file != NULL) {
        fputs(text, s->file);
    }
}

static const char *const type_names[] = {"Real", "Integer", "Boolean", "Enumeration"};

/* One line per fact, tab-separated key=value fields, with the attribute texts of the XML:
 *   dobcbf-interface 1
 *   modelIdentifier=<id>
 *   enumeration=<type>  item=<value>  name=<name>      (one line per item, if any)
 *   vr=<i>  name=<name>  type=<Real|Integer|Boolean|Enumeration>  causality=<c>
 *     variability=<v>  [start=<s>]  [min=<m>]  [max=<M>]  [unit=<u>]   (one line per variable)
 * tests/fmu/test_fmu_artifacts.py rebuilds it from modelDescription.xml. */
static void interface_text(Sink *s) {
    char line[512], value[40];
    int i;
    emit(s, "dobcbf-interface 1\nmodelIdentifier=" MODEL_IDENTIFIER "\n");
#ifdef MODEL_ENUM_TYPE
#define ITEM(v, n, desc)                                                                           \
    snprintf(line, sizeof(line), "enumeration=%s\titem=%d\tname=%s\n", MODEL_ENUM_TYPE, v, n);     \
    emit(s, line);
    MODEL_ENUM_ITEMS(ITEM)
#undef ITEM
#endif
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        const VarInfo *v = &vars[i];
        snprintf(line, sizeof(line), "vr=%d\tname=%s\ttype=%s\tcausality=%s\tvariability=%s", i,
                 v->name, type_names[v->type], causality_name(v->causality),
                 variability_name(v->variability));
        emit(s, line);
        if (has_start(v)) {
            format_start(value, sizeof(value), v);
            emit(s, "\tstart=");
            emit(s, value);
        }
        if (v->type != T_BOOLEAN && v->min > -1e300) {
            format_typed(value, sizeof(value), v, v->min);
            emit(s, "\tmin=");
            emit(s, value);
        }
        if (v->type != T_BOOLEAN && v->max < 1e300) {
            format_typed(value, sizeof(value), v, v->max);
            emit(s, "\tmax=");
            emit(s, value);
        }
        if (v->type == T_REAL && v->unit[0] != '\0') {
            emit(s, "\tunit=");
            emit(s, v->unit);
        }
        emit(s, "\n");
    }
}

/* "{xxxxxxxx-xxxx-8xxx-yxxx-xxxxxxxxxxxx}": a version-8 UUID of SHA-256(interface_text). */
static void instantiation_token(char out[40]) {
    Sha256 hash;
    Sink sink;
    unsigned char d[32];
    sha256_init(&hash);
    sink.hash = &hash;
    sink.file = NULL;
    interface_text(&sink);
    sha256_final(&hash, d);
    d[6] = (unsigned char)((d[6] & 0x0f) | 0x80);
    d[8] = (unsigned char)((d[8] & 0x3f) | 0x80);
    snprintf(out, 40,
             "{%02x%02x%02x%02x-%02x%02x-%02x%02x-%02x%02x-%02x%02x%02x%02x%02x%02x}", d[0], d[1],
             d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11], d[12], d[13], d[14],
             d[15]);
}

static void write_token_header(FILE *f) {
    char token[40];
    instantiation_token(token);
    fputs("/* Generated by xmlgen from the variable table of " MODEL_IDENTIFIER
          " (config.h): do not edit.\n"
          " * The FMI 2 guid / FMI 3 instantiationToken, a hash of the interface. */\n"
          "#ifndef DOBCBF_FMU_TOKEN_H\n#define DOBCBF_FMU_TOKEN_H\n",
          f);
    fprintf(f, "#define INSTANTIATION_TOKEN \"%s\"\n#endif\n", token);
}

static void range_attributes(FILE *f, const VarInfo *v) {
    if (v->min > -1e300) {
        fputs(" min=\"", f);
        typed_number(f, v, v->min);
        fputs("\"", f);
    }
    if (v->max < 1e300) {
        fputs(" max=\"", f);
        typed_number(f, v, v->max);
        fputs("\"", f);
    }
}

static void write_fmi2(FILE *f, int nsources, char **sources) {
    int i, j, n;
    header(f, 0);
    fprintf(f,
            "  <CoSimulation\n    modelIdentifier=\"%s\"\n"
            "    canHandleVariableCommunicationStepSize=\"true\"\n"
            "    canGetAndSetFMUstate=\"true\"\n    canSerializeFMUstate=\"true\"\n"
            "    canNotUseMemoryManagementFunctions=\"true\">\n    <SourceFiles>\n",
            MODEL_IDENTIFIER);
    for (i = 0; i < nsources; i++) {
        fprintf(f, "      <File name=\"%s\"/>\n", sources[i]);
    }
    fputs("    </SourceFiles>\n  </CoSimulation>\n\n", f);
    unit_definitions(f);
#ifdef MODEL_ENUM_TYPE
    fprintf(f, "  <TypeDefinitions>\n    <SimpleType name=\"%s\">\n      <Enumeration>\n",
            MODEL_ENUM_TYPE);
#define ITEM(value, name, desc)                                                                    \
    fprintf(f, "        <Item name=\"%s\" value=\"%d\" description=\"", name, value);             \
    xml_text(f, desc);                                                                             \
    fputs("\"/>\n", f);
    MODEL_ENUM_ITEMS(ITEM)
#undef ITEM
    fputs("      </Enumeration>\n    </SimpleType>\n  </TypeDefinitions>\n", f);
#endif
    log_categories(f);
    default_experiment(f);
    fputs("\n  <ModelVariables>\n", f);
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        const VarInfo *v = &vars[i];
        fprintf(f, "    <!-- index %d -->\n", i + 1);
        fprintf(f, "    <ScalarVariable name=\"%s\" valueReference=\"%d\" causality=\"%s\" variability=\"%s\"",
                v->name, i, causality_name(v->causality), variability_name(v->variability));
        if (v->causality == C_PARAMETER) {
            fputs(" initial=\"exact\"", f);
        } else if (v->causality == C_OUTPUT) {
            fputs(" initial=\"calculated\"", f);
        }
        fputs(" description=\"", f);
        xml_text(f, v->description);
        fputs("\">\n      ", f);
        switch (v->type) {
        case T_REAL:
            fputs("<Real", f);
            if (v->unit[0] != '\0') {
                fprintf(f, " unit=\"%s\"", v->unit);
            }
            break;
        case T_INTEGER:
            fputs("<Integer", f);
            break;
        case T_BOOLEAN:
            fputs("<Boolean", f);
            break;
        default:
#ifdef MODEL_ENUM_TYPE
            fprintf(f, "<Enumeration declaredType=\"%s\"", MODEL_ENUM_TYPE);
#endif
            break;
        }
        if (v->type != T_BOOLEAN) {
            range_attributes(f, v);
        }
        if (has_start(v)) {
            char start[40];
            format_start(start, sizeof(start), v);
            fprintf(f, " start=\"%s\"", start);
        }
        fputs("/>\n    </ScalarVariable>\n", f);
    }
    fputs("  </ModelVariables>\n\n  <ModelStructure>\n    <Outputs>\n", f);
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        if (vars[i].causality != C_OUTPUT) {
            continue;
        }
        fprintf(f, "      <Unknown index=\"%d\" dependencies=\"", i + 1);
        n = 0;
        for (j = 0; j < NUMBER_OF_VARIABLES && OUTPUTS_DEPEND_ON_INPUTS; j++) {
            if (vars[j].causality == C_INPUT) {
                fprintf(f, n++ ? " %d" : "%d", j + 1);
            }
        }
        fputs("\"/>\n", f);
    }
    fputs("    </Outputs>\n    <InitialUnknowns>\n", f);
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        if (vars[i].causality == C_OUTPUT) {
            fprintf(f, "      <Unknown index=\"%d\"/>\n", i + 1);
        }
    }
    fputs("    </InitialUnknowns>\n  </ModelStructure>\n\n</fmiModelDescription>\n", f);
}

static void write_fmi3(FILE *f) {
    int i, j, n;
    header(f, 1);
    fprintf(f,
            "  <CoSimulation\n    modelIdentifier=\"%s\"\n"
            "    canHandleVariableCommunicationStepSize=\"true\"\n"
            "    canGetAndSetFMUState=\"true\"\n    canSerializeFMUState=\"true\"\n"
            "    hasEventMode=\"false\"\n    providesIntermediateUpdate=\"false\"/>\n\n",
            MODEL_IDENTIFIER);
    unit_definitions(f);
#ifdef MODEL_ENUM_TYPE
    fprintf(f, "  <TypeDefinitions>\n    <EnumerationType name=\"%s\">\n", MODEL_ENUM_TYPE);
#define ITEM(value, name, desc)                                                                    \
    fprintf(f, "      <Item name=\"%s\" value=\"%d\" description=\"", name, value);               \
    xml_text(f, desc);                                                                             \
    fputs("\"/>\n", f);
    MODEL_ENUM_ITEMS(ITEM)
#undef ITEM
    fputs("    </EnumerationType>\n  </TypeDefinitions>\n", f);
#endif
    log_categories(f);
    default_experiment(f);
    fputs("\n  <ModelVariables>\n", f);
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        const VarInfo *v = &vars[i];
        static const char *const elements[] = {"Float64", "Int32", "Boolean", "Enumeration"};
        fprintf(f, "    <%s name=\"%s\" valueReference=\"%d\" causality=\"%s\" variability=\"%s\"",
                elements[v->type], v->name, i, causality_name(v->causality),
                variability_name(v->variability));
        if (v->causality == C_PARAMETER) {
            fputs(" initial=\"exact\"", f);
        } else if (v->causality == C_OUTPUT) {
            fputs(" initial=\"calculated\"", f);
        }
#ifdef MODEL_ENUM_TYPE
        if (v->type == T_ENUM) {
            fprintf(f, " declaredType=\"%s\"", MODEL_ENUM_TYPE);
        }
#endif
        if (v->type == T_REAL && v->unit[0] != '\0') {
            fprintf(f, " unit=\"%s\"", v->unit);
        }
        if (v->type != T_BOOLEAN) {
            range_attributes(f, v);
        }
        if (has_start(v)) {
            char start[40];
            format_start(start, sizeof(start), v);
            fprintf(f, " start=\"%s\"", start);
        }
        fputs(" description=\"", f);
        xml_text(f, v->description);
        fputs("\"/>\n", f);
    }
    fputs("  </ModelVariables>\n\n  <ModelStructure>\n", f);
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        if (vars[i].causality != C_OUTPUT) {
            continue;
        }
        fprintf(f, "    <Output valueReference=\"%d\"", i);
        if (OUTPUTS_DEPEND_ON_INPUTS) {
            fputs(" dependencies=\"", f);
            n = 0;
            for (j = 0; j < NUMBER_OF_VARIABLES; j++) {
                if (vars[j].causality == C_INPUT) {
                    fprintf(f, n++ ? " %d" : "%d", j);
                }
            }
            fputs("\"", f);
        } else {
            fputs(" dependencies=\"\"", f);
        }
        fputs("/>\n", f);
    }
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        if (vars[i].causality == C_OUTPUT) {
            fprintf(f, "    <InitialUnknown valueReference=\"%d\"/>\n", i);
        }
    }
    fputs("  </ModelStructure>\n\n</fmiModelDescription>\n", f);
}

static void write_build_description(FILE *f, int nsources, char **sources) {
    int i;
    fputs("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiBuildDescription fmiVersion=\"3.0\">\n",
          f);
    fprintf(f, "  <BuildConfiguration modelIdentifier=\"%s\">\n", MODEL_IDENTIFIER);
    fputs("    <SourceFileSet language=\"C99\">\n", f);
    for (i = 0; i < nsources; i++) {
        fprintf(f, "      <SourceFile name=\"%s\"/>\n", sources[i]);
    }
    fputs("    </SourceFileSet>\n", f);
    fputs("    <Library name=\"m\"/>\n", f);
    fputs("  </BuildConfiguration>\n</fmiBuildDescription>\n", f);
}

int main(int argc, char **argv) {
    FILE *f;
    if (argc < 3) {
        fprintf(stderr, "usage: %s fmi2|fmi3|build|token|interface OUT [SOURCE.c ...]\n", argv[0]);
        return 2;
    }
    if (!check_table()) {
        return 1;
    }
    f = fopen(argv[2], "w");
    if (f == NULL) {
        perror(argv[2]);
        return 1;
    }
    if (strcmp(argv[1], "fmi2") == 0) {
        write_fmi2(f, argc - 3, argv + 3);
    } else if (strcmp(argv[1], "fmi3") == 0) {
        write_fmi3(f);
    } else if (strcmp(argv[1], "build") == 0) {
        write_build_description(f, argc - 3, argv + 3);
    } else if (strcmp(argv[1], "token") == 0) {
        write_token_header(f);
    } else if (strcmp(argv[1], "interface") == 0) {
        Sink sink;
        sink.hash = NULL;
        sink.file = f;
        interface_text(&sink);
    } else {
        fprintf(stderr, "xmlgen: unknown kind '%s'\n", argv[1]);
        fclose(f);
        return 2;
    }
    return fclose(f) == 0 ? 0 : 1;
}
