/* The rules of the rig, each with a name, so that a test can show that each one matters.
 *
 * In the firmware every RULE(x) is the constant 1 and the compiler removes it.  Built with
 * -DRIG_MUTATION_TESTING (the test extension tests/helpers/rig_c.py builds; never the
 * board) RULE(x) is false while the global `rig_mutant` names x: the rule is removed, and
 * tests/test_fw_mutants.py checks that the equality test then fails. */
#ifndef RIG_RULES_H
#define RIG_RULES_H

#define RIG_RULES(X) \
    X(START_DISARMED)          /* DISARMED at start */ \
    X(ARM_ON_STATUS_ARMED)     /* a valid ControllerStatus ARMED arms */ \
    X(NO_ARM_RELAY_OPEN)       /* never re-armed with the relay open */ \
    X(ARM_RESTARTS_CMD_TIMER)  /* the command timeout runs from the arming */ \
    X(CTRL_FAULT)              /* ControllerStatus FAULT while armed: latch CTRL_FAULT */ \
    X(CTRL_IDLE_DISARMS)       /* ControllerStatus IDLE while armed: DISARMED, nothing latched */ \
    X(CMD_ONLY_WHEN_ARMED)     /* commands ignored unless armed */ \
    X(BOTH_DUTIES)             /* both duties non-zero: latch BOTH_DUTIES */ \
    X(STALE_BY_AGE)            /* heating answering a report older than the max age: refused */ \
    X(UNKNOWN_REPORT)          /* heating answering a report not sent (or answered): refused */ \
    X(ANSWER_ONCE)             /* a report's first answer uses it up */ \
    X(ZERO_DUTY_ALWAYS)        /* a zero-duty command is applied whatever it answers */ \
    X(CMD_TIMEOUT)             /* no applied command for the timeout: latch CMD_TIMEOUT */ \
    X(CTRL_STATUS_TIMEOUT)     /* no valid ControllerStatus for the timeout: latch */ \
    X(JUDGE_AT_DRAIN)          /* timeouts judged where the drain began */ \
    X(OVERTEMP)                /* a wire at the limit: latch OVERTEMP */ \
    X(TEMP_UNREADABLE)         /* a wire's temperature unreadable: latch OVERTEMP too */ \
    X(OVERTEMP_OPENS_RELAY)    /* ... and open the main relay */ \
    X(LATCH_HEATERS_OFF)       /* a latch turns both heaters off at once */ \
    X(FIRST_FAULT_KEPT)        /* the first fault since start is kept */ \
    X(LATCHED_FAULT_KEPT)      /* while latched, the fault shown is the latch's first */ \
    X(NOT_ARMED_HEATERS_OFF)   /* safety net: no heater on unless armed */ \
    X(E2E_LENGTH)              /* receiver: wrong length rejected */ \
    X(E2E_CRC)                 /* receiver: CRC checked */ \
    X(E2E_REPEATED)            /* receiver: repeated counter rejected */ \
    X(E2E_SKIPPED)             /* receiver: a jump beyond the tolerance rejected */ \
    X(E2E_RESYNC)              /* receiver: re-synchronised on a rejected jump */ \
    X(E2E_RANGE)               /* receiver: every value within its DBC range */ \
    X(REJECTED_COUNTED)        /* rejected HeaterCommands counted in RigStatus */ \
    X(REJECTED_SATURATES)      /* ... saturating at 255 */ \
    X(OWN_ECHO_DROPPED)        /* the rig's own frames coming back are dropped uncounted */ \
    X(SEQ_PER_REPORT)          /* EncoderReport.seq +1 per report */ \
    X(STATUS_PERIOD)           /* RigStatus every status_every ticks, from the first */ \
    X(HEATER_READBACK)         /* RigStatus heater bits read back the outputs */ \
    X(TEMP_CLAMP)              /* temperatures clamped to the DBC range */ \
    X(ANGLE_CLAMP)             /* angle clamped to the DBC range */ \
    X(RATE_CLAMP)              /* rate clamped to the DBC range */ \
    X(RATE_PRIMED)             /* the first sample sets the reference, rate 0 */ \
    X(RATE_FILTER)             /* the rate low-pass (backward Euler) */ \
    X(RATE_ACTUAL_DT)          /* a late sample divides by the time that elapsed */

#define RIG_RULE_ID(name) RIG_RULE_##name,
enum { RIG_RULE_NONE = 0, RIG_RULES(RIG_RULE_ID) RIG_RULE_COUNT };
#undef RIG_RULE_ID

#ifdef RIG_MUTATION_TESTING
extern int rig_mutant;                    /* the removed rule; RIG_RULE_NONE: none */
extern const char *const rig_rule_names[RIG_RULE_COUNT];
#define RULE(name) (rig_mutant != RIG_RULE_##name)
#else
#define RULE(name) 1
#endif

#endif
