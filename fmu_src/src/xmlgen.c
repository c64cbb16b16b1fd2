/* Build-time tool: writes modelDescription.xml (FMI 2.0 or 3.0) and buildDescription.xml for
 * one model from its variable table (config.h), so the XML and the binary cannot disagree.
 *
 *   xmlgen fmi2  OUT.xml SOURCE.c...   FMI 2.0 model description (sources listed as SourceFiles)
 *   xmlgen fmi3  OUT.xml               FMI 3.0 model description
 *   xmlgen build OUT.xml SOURCE.c...   FMI 3.0 buildDescription.xml
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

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
static void number(FILE *f, double v) {
    char buf[40];
    int prec;
    for (prec = 1; prec <= 17; prec++) {
        snprintf(buf, sizeof(buf), "%.*g", prec, v);
        if (strtod(buf, NULL) == v) {
            break;
        }
    }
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

static void header(FILE *f, int fmi3) {
    fputs("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription\n", f);
    fprintf(f, "  fmiVersion=\"%s\"\n  modelName=\"%s\"\n", fmi3 ? "3.0" : "2.0", MODEL_IDENTIFIER);
    fprintf(f, "  %s=\"%s\"\n", fmi3 ? "instantiationToken" : "guid", INSTANTIATION_TOKEN);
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
static void typed_number(FILE *f, const VarInfo *v, double value) {
    if (v->type == T_REAL) {
        number(f, value);
    } else {
        fprintf(f, "%ld", (long)value);
    }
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

static int has_start(const VarInfo *v) {
    return v->causality == C_PARAMETER || v->causality == C_INPUT;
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
            fputs(" start=\"", f);
            if (v->type == T_BOOLEAN) {
                fputs(v->start != 0.0 ? "true" : "false", f);
            } else {
                typed_number(f, v, v->start);
            }
            fputs("\"", f);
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
            fputs(" start=\"", f);
            if (v->type == T_BOOLEAN) {
                fputs(v->start != 0.0 ? "true" : "false", f);
            } else {
                typed_number(f, v, v->start);
            }
            fputs("\"", f);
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
        fprintf(stderr, "usage: %s fmi2|fmi3|build OUT.xml [SOURCE.c ...]\n", argv[0]);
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
    } else {
        fprintf(stderr, "xmlgen: unknown kind '%s'\n", argv[1]);
        fclose(f);
        return 2;
    }
    return fclose(f) == 0 ? 0 : 1;
}
