/* The host port's messages on stderr (port.h): in a file of their own, below the links,
 * the pins and main.c, which all say what went wrong the same way. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "port.h"

static void say(const char *fmt, va_list ap)
{
    fputs("rig_posix: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
}

void port_warn(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    say(fmt, ap);
    va_end(ap);
}

void port_die(int status, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    say(fmt, ap);
    va_end(ap);
    exit(status);
}
